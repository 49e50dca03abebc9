"""The firmware's memory over a long hover, and the onboard log's growth, in one run.

    python bench/memory.py [--minutes 60] [--scenario hover] [--every 1]

Flies ``--scenario`` (default ``hover``: on the ground, then the onboard estimator, EST_SOURCE 1)
in this process with the in-process engine, the firmware's log written to a file as a flight
writes it: arm, take off to 5 m, then hover for ``--minutes`` simulated minutes (the simulated
battery held at 50 % by ``SIM_BAT_MIN_PCT``, as PX4's SITL battery, so no battery failsafe ends the hover). Every ``--every``
simulated minutes it prints the process's resident memory (``/proc/self/statm``; the baseline is
the first minute, so start-up allocations do not count), with ``--trace`` the Python heap traced
by tracemalloc (the firmware's and the plant's objects), and the log file's size. The figures: the growth of each
after the first minute, absolute and per hour, and the ratio of the last to the first minute's.
Goal: memory flat within 2 MB after the first minute over an hour (docs/benchmarks.md).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs_tools.cli import one_blas_thread  # noqa: E402

one_blas_thread()

from pymavlink.dialects.v20 import common as M  # noqa: E402

from gcs_tools.engine import InProcessFlight  # noqa: E402
from sitl_plant import scenario as scenario_mod  # noqa: E402

PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE / 2**20


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--scenario", default="hover")
    ap.add_argument("--every", type=float, default=1.0, help="simulated minutes between reports")
    ap.add_argument("--trace", action="store_true", help="also the Python heap (tracemalloc: about 3 x slower)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="a firmware parameter (repeatable); the simulated battery is held at 50 %% "
                         "(SIM_BAT_MIN_PCT=50) unless given, so that the hover lasts the whole run")
    a = ap.parse_args(argv)
    path = scenario_mod.resolve(a.scenario)
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "hover.tlog"
        duration_s = 20.0 + a.minutes * 60.0
        params = ["EST_ALIGN=0", "SIM_BAT_MIN_PCT=50", *a.param]      # later entries win
        flight = InProcessFlight(path, str(log), params, duration_s=duration_s, progress_s=1e9)
        gcs = flight.fw.gcs
        mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
        rx = M.MAVLink(None)

        def command(cmd: int, *params: float) -> None:
            p = list(params) + [0.0] * (7 - len(params))
            gcs.handle(rx.decode(bytearray(M.MAVLink_command_long_message(1, 1, cmd, 0, *p).pack(mav))),
                       flight.sim.time_us)

        def fly_until(t_s: float) -> None:
            while flight.sim.time_us < t_s * 1e6:
                flight.fly_one_period()

        fly_until(2.0)
        command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        home = flight.fw.ap.home_amsl_m() or 0.0
        command(M.MAV_CMD_NAV_TAKEOFF, math.nan, 0, 0, math.nan, math.nan, math.nan, home + 5.0)
        fly_until(20.0)
        if a.trace:
            tracemalloc.start()
        rows = []
        start = time.monotonic()
        k = 0
        while True:
            k += 1
            t_s = 20.0 + k * a.every * 60.0
            if t_s > duration_s + 1e-6:
                break
            fly_until(t_s)
            flight.fw.flog.flush()
            heap = tracemalloc.get_traced_memory()[0] if a.trace else math.nan
            rows.append((k * a.every, rss_mb(), heap / 2**20, log.stat().st_size / 2**20))
            m, rss, heap_mb, log_mb = rows[-1]
            print(f"  {m:6.1f} min  rss {rss:7.2f} MB  heap {heap_mb:7.3f} MB  log {log_mb:8.2f} MB  "
                  f"({time.monotonic() - start:.0f} s wall, z {flight.fw.ap.state.position_m[2]:+.2f} m)", flush=True)
        flight.fw.close()
    if len(rows) < 2:
        print("too short: at least two reports are needed (--minutes > --every)")
        return 1
    first, last = rows[0], rows[-1]
    hours = (last[0] - first[0]) / 60.0
    print(f"after the first {first[0]:g} min, over {last[0] - first[0]:g} simulated min:")
    for name, i in (("resident memory", 1), ("traced heap", 2))[:2 if a.trace else 1]:
        growth = last[i] - first[i]
        print(f"  {name:16s} {first[i]:8.2f} -> {last[i]:8.2f} MB: {growth:+.3f} MB ({growth / hours:+.3f} MB/h), "
              f"ratio {last[i] / first[i]:.4f}")
    print(f"  onboard log      {first[3]:8.2f} -> {last[3]:8.2f} MB: {(last[3] - first[3]) / hours:.1f} MB/h")
    return 0


if __name__ == "__main__":
    sys.exit(main())
