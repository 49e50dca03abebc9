"""Real-time scheduling for a vehicle paced to the wall clock: ``--sched auto|fifo|normal``.

Beside a CPU-bound process, a vehicle under the normal scheduler is woken up to milliseconds late:
the kernel lets the busy process finish its time slice first (on the 2-core development machine
the sample-period error's p99 was 2.3 ms beside one busy loop, against 0.5 ms idle, with the
plant's own sends late by as much). A process under ``SCHED_FIFO`` preempts every normal process
the moment it wakes. PX4's POSIX build (its SITL) asks for ``SCHED_FIFO`` for every task it
spawns and, where that is not permitted (not root, no ``CAP_SYS_NICE``, ``ulimit -r`` 0), runs them
under the normal scheduler without complaint; the plant and the firmware do the same here, and say
once which one they got.

* **Which runs ask for it (``auto``).** A single vehicle paced to the wall clock (``run
  --realtime``, ``up`` at a ``--speed`` or ``--realtime``): its two processes sleep most of each
  period (about a third of a core together), so they cannot starve the rest of the machine. Not an
  unpaced lockstep run (it takes every core it is given: under ``SCHED_FIFO`` nothing else would
  run), and not a fleet (sixteen vehicles can need more than two cores: the ground station, the
  supervisor and the bridge would then get nothing). ``fifo`` asks for it in every case, ``normal``
  never.
* **Which priority.** The lowest real-time one (``FIFO_PRIORITY``, 1): above every normal process,
  below the system's own real-time threads (interrupt threads run at 50).
* **Not inherited.** ``SCHED_RESET_ON_FORK``: a child of the process starts under the normal
  scheduler.

:func:`fifo_wanted` is the pure decision; :func:`enter` is the system call, made once by each
process before its loop.
"""
from __future__ import annotations

import argparse
import os
from typing import NamedTuple

CHOICES = ("auto", "fifo", "normal")
FIFO_PRIORITY = 1


def fifo_wanted(choice: str, paced: bool, instances: int) -> bool:
    """Whether a run's processes ask for ``SCHED_FIFO``: ``choice`` is ``--sched``; ``paced``, the
    plant follows the wall clock (real time, or lockstep at a ``--speed``); ``instances``, the
    vehicles of the run."""
    if choice not in CHOICES:
        raise ValueError(f"--sched {choice!r}: expected one of {', '.join(CHOICES)}")
    if choice == "auto":
        return paced and instances == 1
    return choice == "fifo"


def add_argument(ap: argparse.ArgumentParser) -> None:
    """``--sched`` of the launchers (``quadsitl run``, ``quadsitl up``)."""
    ap.add_argument("--sched", choices=CHOICES, default="auto",
                    help="the vehicles' scheduler: auto (default) SCHED_FIFO where permitted for one vehicle paced "
                         "to the wall clock, the normal scheduler otherwise; fifo: SCHED_FIFO where permitted; "
                         "normal: never SCHED_FIFO")


def add_process_argument(ap: argparse.ArgumentParser) -> None:
    """``--sched-fifo`` of the plant and the firmware (the launchers pass it where :func:`fifo_wanted`)."""
    ap.add_argument("--sched-fifo", action="store_true",
                    help="run the loop under SCHED_FIFO (priority 1) where permitted, the normal scheduler otherwise, "
                         "as PX4's POSIX build runs its tasks (quadsitl run/up pass it for one vehicle paced to the "
                         "wall clock: simlink.sched)")


class Scheduling(NamedTuple):
    """What a process got (its statistics' ``sched`` field, and its one line of log)."""
    policy: str            # "fifo" or "normal"
    detail: str            # for the log line: the priority, or why the normal scheduler

    def text(self) -> str:
        return f"scheduling: {self.detail}"


def enter(priority: int = FIFO_PRIORITY) -> Scheduling:
    """Ask for ``SCHED_FIFO`` at ``priority`` for this process; the normal scheduler where that is
    not permitted or not available (never an error: the run goes on either way)."""
    policy = getattr(os, "SCHED_FIFO", None)
    if policy is None or not hasattr(os, "sched_setscheduler"):
        return Scheduling("normal", "normal (this system has no SCHED_FIFO)")
    try:
        os.sched_setscheduler(0, policy | getattr(os, "SCHED_RESET_ON_FORK", 0), os.sched_param(priority))
    except PermissionError:
        return Scheduling("normal", "normal (SCHED_FIFO not permitted: run as root, give the interpreter "
                                    "CAP_SYS_NICE, or raise `ulimit -r`; see docs/running.md)")
    except OSError as exc:
        return Scheduling("normal", f"normal (SCHED_FIFO refused: {exc.strerror})")
    return Scheduling("fifo", f"SCHED_FIFO, priority {priority}")
