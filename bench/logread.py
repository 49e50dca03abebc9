"""The onboard log read back: the vectorised reader of the firmware's layout against pymavlink's parser.

    python bench/logread.py [--scenario default] [--duration 220] [--repeat 3]

Flies ``--scenario`` for ``--duration`` simulated seconds in this process (the in-process engine
writes the same .tlog as the two-process lockstep), then reads the log with
:func:`gcs_tools.logread.read_log_fast` and :func:`gcs_tools.logread.read_log_pymavlink`
alternately, ``--repeat`` times each, and prints the best time of each, per iteration, and their
ratio (the goal: the fast reader at least 20x pymavlink's). Both readers' contents are compared
first (the same columns, value for value). Also prints the flight's wall time, so that reading
the log back can be set against it (``quadsitl run`` judges a two-process flight on its log).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs_tools.cli import one_blas_thread  # noqa: E402

one_blas_thread()

import numpy as np  # noqa: E402

from gcs_tools import logread  # noqa: E402
from gcs_tools.engine import fly_inprocess  # noqa: E402
from sitl_plant import scenario as scenario_mod  # noqa: E402


def best_s(read, path: str, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        read(path)
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--duration", type=float, default=220.0, help="simulated seconds")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    path = scenario_mod.resolve(args.scenario)
    with tempfile.TemporaryDirectory() as tmp:
        log = str(Path(tmp) / "bench.tlog")
        flight = fly_inprocess(path, log, duration_s=args.duration, progress_s=1e9)
        fast, ref = logread.read_log_fast(log), logread.read_log_pymavlink(log)
        assert fast is not None, "the fast reader refused an intact log"
        assert fast.columns.keys() == ref.columns.keys() and np.array_equal(fast.time_us, ref.time_us)
        assert all(np.array_equal(fast[k], ref[k], equal_nan=True) for k in ref.columns)
        n = len(ref.time_us)
        fast_s = pym_s = float("inf")
        for _ in range(args.repeat):          # alternately, so that both see the same machine
            fast_s = min(fast_s, best_s(logread.read_log_fast, log, 1))
            pym_s = min(pym_s, best_s(logread.read_log_pymavlink, log, 1))
        size_mb = Path(log).stat().st_size / 1e6
    print(f"{args.scenario}, {args.duration:g} s simulated: {n} iterations, log {size_mb:.1f} MB; "
          f"flight {flight.wall_s:.2f} s in process")
    print(f"  pymavlink (read_log_pymavlink) {pym_s:7.3f} s  {pym_s / n * 1e6:6.1f} us/iteration")
    print(f"  vectorised (read_log_fast)     {fast_s:7.3f} s  {fast_s / n * 1e6:6.1f} us/iteration")
    print(f"  ratio {pym_s / fast_s:.1f}x (goal >= 20x); the fast read is {fast_s / flight.wall_s:.1%} "
          f"of the in-process flight")
    return 0


if __name__ == "__main__":
    sys.exit(main())
