"""The spin-budget policy (simlink.spin) on synthetic time: a model peer answers after a given
delay, a blocked wait costs a wake-up latency on top, and a spin on a shared core delays the peer."""
import argparse

import pytest

from simlink import spin
from simlink.spin import SpinPolicy, parse_spin_us, policy_for

WAKE_NS = 50_000          # a blocked process wakes this long after its data arrives
TURNAROUND_NS = 100_000   # the peer's answer, when it has a core


def fly(policy: SpinPolicy, waits: int, shared_core: bool, turnaround_ns: int = TURNAROUND_NS) -> tuple[int, int]:
    """Total synthetic wall time of ``waits`` waits and how many of them spun.

    Own core: the answer comes ``turnaround_ns`` after the wait starts; a spin catches it at once
    if the budget is long enough, a blocked wait ``WAKE_NS`` later. Shared core (another busy
    process): while this process spins the peer cannot run, so a spin is never answered; the
    peer starts when the spin gives up."""
    total = spun = 0
    for _ in range(waits):
        budget = policy.budget_ns()
        if budget > 0:
            spun += 1
        if budget > 0 and not shared_core and turnaround_ns < budget:
            elapsed = turnaround_ns
        else:
            elapsed = budget + turnaround_ns + WAKE_NS
        policy.waited(budget, elapsed)
        total += elapsed
    return total, spun


def test_a_fixed_budget_never_changes():
    p = policy_for(500.0)
    for elapsed in (10_000, 5_000_000, 0):
        p.waited(p.budget_ns(), elapsed)
        assert p.budget_ns() == 500_000
    block = policy_for(0.0)
    block.waited(0, 3_000_000)
    assert block.budget_ns() == 0 and not block.adaptive


def test_on_its_own_core_it_spins_at_every_wait_with_a_learned_budget():
    p = policy_for(None)
    assert p.budget_ns() == spin.MAX_SPIN_NS            # nothing learned yet: the cap
    total, spun = fly(p, 2000, shared_core=False)
    assert spun == 2000 and p.blocked == 0 and p.misses == 0
    assert p.budget_ns() == pytest.approx(spin.SPIN_FACTOR * TURNAROUND_NS, rel=1e-6)
    fixed_total, _ = fly(policy_for(2000.0), 2000, shared_core=False)
    assert total <= fixed_total                         # as fast as the former fixed 2 ms spin
    block_total, _ = fly(policy_for(0.0), 2000, shared_core=False)
    assert block_total / total >= 1.4                   # the gain of polling is kept


def test_beside_a_busy_core_it_blocks_and_probes_rarely():
    p = policy_for(None)
    total, spun = fly(p, 20_000, shared_core=True)
    block_total, _ = fly(policy_for(0.0), 20_000, shared_core=True)
    fixed_total, _ = fly(policy_for(2000.0), 20_000, shared_core=True)
    assert spun <= (20_000 >> spin.MAX_LEVEL) + 10       # one probe per 2**MAX_LEVEL waits, after a few
    assert block_total / total >= 0.9                   # within 10 % of blocking at once
    assert fixed_total > 5 * total                      # the fixed spin collapses
    assert p.state().level == spin.MAX_LEVEL


def test_it_spins_again_when_the_machine_is_free_again():
    p = policy_for(None)
    fly(p, 5000, shared_core=True)
    fly(p, 2 ** (spin.MAX_LEVEL + 1) * 2, shared_core=False)   # back-off unwinds through the levels
    _, spun = fly(p, 100, shared_core=False)
    assert spun == 100 and p.state().level == 0


@pytest.mark.parametrize("hit_every, low, high", [(2, 0.0, 0.01), (10, 0.6, 0.8), (100, 0.9, 1.0)])
def test_spinning_goes_on_only_while_most_probes_pay(hit_every, low, high):
    """``hit_every`` = k: every k-th probe misses (k = 2: half the probes pay, k = 10: nine in ten);
    the share of waits that spin is between ``low`` and ``high``."""
    p = policy_for(None)
    probes = spun = 0
    for _ in range(20_000):
        budget = p.budget_ns()
        if budget > 0:
            spun += 1
            probes += 1
            p.waited(budget, budget if probes % hit_every == 0 else TURNAROUND_NS)
        else:
            p.waited(0, TURNAROUND_NS + WAKE_NS)
    assert low <= spun / 20_000 <= high, spun


def test_the_budget_stays_between_its_bounds():
    p = policy_for(None)
    for _ in range(200):
        p.waited(p.budget_ns(), 1_000)                  # an answer already waiting
    assert p.budget_ns() == spin.MIN_SPIN_NS
    q = SpinPolicy(max_ns=300_000)
    for _ in range(200):
        q.waited(q.budget_ns(), 290_000)                # answered just inside the cap
    assert q.budget_ns() == 300_000 and q.misses == 0


def test_the_state_reports_what_it_learned():
    p = policy_for(None)
    fly(p, 10, shared_core=True)
    r = p.state().report()
    assert r["spin_misses"] >= 1 and r["spin_blocked"] >= 1 and r["spin_hits"] == 0
    assert r["spin_misses"] + r["spin_blocked"] == 10


def test_the_option_text():
    assert parse_spin_us("auto") is None and parse_spin_us(" AUTO ") is None
    assert parse_spin_us("0") == 0.0 and parse_spin_us("2000") == 2000.0
    for bad in ("-1", "nan", "inf", "fast"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_spin_us(bad)
    assert spin.spin_text(None) == "auto" and spin.spin_text(500.0) == "500"
