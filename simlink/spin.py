"""How long a lockstep process polls for its peer before it blocks: the spin-budget policy.

A blocked process wakes tens of microseconds after its input arrives (about 50 us on this
project's virtual machines), a polling one at once, so polling for the peer doubles the lockstep
real-time factor when each process has a core. When the cores are shared (another busy process, a
fleet, a test run), a polling process takes the core its peer needs to answer: polling then
delays the answer it waits for (beside one busy core a fixed 2 ms spin ran 12x slower than
blocking). The policy spins only while spinning pays:

* **A learned budget.** A spin that ends with data is a hit; the budget is ``SPIN_FACTOR`` times
  the running mean of the hits' wait times (the peer's measured turnaround), between
  ``MIN_SPIN_NS`` and the cap (``--spin-us``'s 2000 us by default): a peer that answers in 100 us
  is polled for 400 us, not 2 ms.
* **Exponential back-off.** A spin that ends without data (a miss: the wait blocked after all)
  raises the back-off level by ``MISS_STEP``, a hit lowers it by one; at level ``n`` > 0 the next
  ``2**n - 1`` waits block at once, then one wait probes (spins) again. Spinning therefore goes on
  only while at least two of three probes are answered within the budget; while spins keep
  failing the process blocks, re-probing once every ``2**MAX_LEVEL`` waits at most.

Pure: no clock inside. The shell asks :meth:`SpinPolicy.budget_ns` before each wait and reports
:meth:`SpinPolicy.waited` with the budget used and the measured duration of the wait.
A fixed policy (``--spin-us N``) always answers ``N``; ``--spin-us 0`` always blocks.
"""
from __future__ import annotations

import argparse
from typing import NamedTuple

MAX_SPIN_NS = 2_000_000     # the adaptive budget's cap (the former fixed default)
MIN_SPIN_NS = 20_000        # never poll shorter than this: below it, a spin never catches a hand-off
SPIN_FACTOR = 4             # budget = this x the mean wait of the spins that were answered
MEAN_WEIGHT = 1 / 16        # weight of a new hit in the running mean
MISS_STEP = 2               # back-off levels a miss adds (a hit removes one)
MAX_LEVEL = 10              # at most 2**10 - 1 = 1023 blocked waits between two probes


class SpinState(NamedTuple):
    """What the policy has learned (reported in the processes' statistics)."""
    budget_ns: int          # the budget a probe would use now
    level: int              # back-off level: 0 spins at every wait
    hits: int
    misses: int
    blocked: int            # waits that blocked at once (back-off)

    def report(self) -> dict[str, float | int]:
        """The statistics files' fields (``spin_budget_us``, ``spin_level``, ``spin_hits``, ...)."""
        return {"spin_budget_us": self.budget_ns / 1e3, "spin_level": self.level, "spin_hits": self.hits,
                "spin_misses": self.misses, "spin_blocked": self.blocked}


class SpinPolicy:
    """The spin budget for each wait: adaptive (``fixed_ns=None``, capped at ``max_ns``) or fixed."""

    def __init__(self, fixed_ns: int | None = None, max_ns: int = MAX_SPIN_NS) -> None:
        self.fixed_ns = fixed_ns
        self.max_ns = max_ns
        self._mean_ns = 0.0             # mean wait of the hits (0: none yet, spin up to the cap)
        self._level = 0
        self._skip = 0                  # waits still to block at once before the next probe
        self.hits = self.misses = self.blocked = 0

    @property
    def adaptive(self) -> bool:
        return self.fixed_ns is None

    def _learned_ns(self) -> int:
        if self._mean_ns <= 0.0:
            return self.max_ns
        return int(min(max(SPIN_FACTOR * self._mean_ns, MIN_SPIN_NS), self.max_ns))

    def budget_ns(self) -> int:
        """How long to poll before blocking in the next wait (0: block at once)."""
        if self.fixed_ns is not None:
            return self.fixed_ns
        return 0 if self._skip > 0 else self._learned_ns()

    def waited(self, budget_ns: int, elapsed_ns: int) -> None:
        """One wait is over: it polled up to ``budget_ns`` (0: blocked at once) and took ``elapsed_ns``
        until data came or its timeout ended."""
        if self.fixed_ns is not None:
            return
        if budget_ns <= 0:
            self.blocked += 1
            self._skip = max(self._skip - 1, 0)
            return
        if elapsed_ns < budget_ns:      # the peer answered while we polled
            self.hits += 1
            self._mean_ns = float(elapsed_ns) if self._mean_ns <= 0.0 else \
                self._mean_ns + MEAN_WEIGHT * (elapsed_ns - self._mean_ns)
            self._level = max(self._level - 1, 0)
        else:
            self.misses += 1
            self._level = min(self._level + MISS_STEP, MAX_LEVEL)
        self._skip = (1 << self._level) - 1

    def state(self) -> SpinState:
        return SpinState(self.budget_ns() if self.fixed_ns is not None else self._learned_ns(),
                         self._level, self.hits, self.misses, self.blocked)


def parse_spin_us(text: str) -> float | None:
    """``--spin-us``: ``auto`` (None: the adaptive policy), or a fixed budget in us (0: block at once)."""
    if text.strip().lower() == "auto":
        return None
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not value >= 0.0 or value == float("inf"):      # also NaN
        raise argparse.ArgumentTypeError(f"{text!r}: expected auto or a duration >= 0 us")
    return value


def spin_text(spin_us: float | None) -> str:
    """A ``--spin-us`` value as its command-line text (``auto`` for the adaptive policy)."""
    return "auto" if spin_us is None else f"{spin_us:g}"


def policy_for(spin_us: float | None) -> SpinPolicy:
    """The policy of a ``--spin-us`` value (:func:`parse_spin_us`)."""
    return SpinPolicy(None if spin_us is None else round(spin_us * 1000))
