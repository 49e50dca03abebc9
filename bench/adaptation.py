"""Cost of adaptation: per-iteration firmware compute time and lockstep RTF for fixed / MIAC / MRAC.

    python bench/adaptation.py [--duration 30] [--iterations 20000] [--repeats 15]

In-process: InnerLoop.step on a recorded-like hover with a square-wave reference
(perf_counter_ns per call). Through the processes: the Fig. 7 scenario flown in lockstep
with ATT_MODE = 0, 1, 2 in the same run; the ratio against fixed is the figure of merit
(the goal: adaptation may cost at most 10 % of the real-time factor).
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fc_firmware.vehicle.inner_loop import InnerLoop, Sample
from fc_firmware.parameters.param_table import make_param_table
from sitl_plant.scenario import Scenario
from sitl_plant.vehicle import Vehicle

ROOT = Path(__file__).resolve().parents[1]
MODES = {0: "fixed", 1: "MIAC", 2: "MRAC"}


def step_cost_us(mode: int, n: int) -> tuple[float, float]:
    p = make_param_table()
    p.update({"VEH_ARM_START": 1, "ATT_MODE": mode, "REF_MODE": 2})
    fc = InnerLoop(p)
    v = Vehicle(Scenario())
    samples = []
    for _ in range(n):     # closed loop once to get realistic samples
        x = v.x
        s = Sample(v.time_us, tuple(x[3:7]), tuple(x[7:10]), x[12])
        samples.append(s)
        v.step([c * 600 for c in fc.step(s).controls])
    fc = InnerLoop(p)
    times = []
    for s in samples:
        t0 = time.perf_counter_ns()
        fc.step(s)
        times.append(time.perf_counter_ns() - t0)
    times.sort()
    return statistics.fmean(times) / 1e3, times[int(0.99 * len(times))] / 1e3


def rtf(mode: int, duration: float) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        stats = Path(tmp) / "plant.json"
        cmd = [sys.executable, "-m", "gcs_tools.cli", "run", "fig7", "--duration", str(duration), "--param",
               f"ATT_MODE={mode}", "--log", str(Path(tmp) / "a.tlog"), "--plant-stats", str(stats),
               "--progress-s", "1000"]
        res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if res.returncode:
            raise SystemExit(res.stderr)
        return json.loads(stats.read_text())["rtf"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--iterations", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=15,
                    help="rounds of one RTF run per mode; the median of each round's ratio to fixed is reported")
    a = ap.parse_args()
    costs, runs = {}, {mode: [] for mode in MODES}
    for mode, name in MODES.items():
        print(f"[{name}] in-process step cost ({a.iterations} iterations) ...", flush=True)
        costs[mode] = step_cost_us(mode, a.iterations)
    order = list(MODES)
    for r in range(a.repeats):         # interleaved, order rotated: machine drift hits every mode alike
        for mode in order[r % 3:] + order[:r % 3]:
            print(f"[{MODES[mode]}] lockstep run {r + 1}/{a.repeats} ...", flush=True)
            runs[mode].append(rtf(mode, a.duration))
    rtfs = {mode: statistics.median(v) for mode, v in runs.items()}
    # paired: each round's ratio to the fixed run of the same round, so slow drift cancels
    ratios = {mode: statistics.median(m / f for m, f in zip(runs[mode], runs[0])) for mode in MODES}
    print()
    print(f"{'mode':6s} {'step mean us':>12s} {'step p99 us':>12s} {'step vs fixed':>14s} {'RTF median':>11s} "
          f"{'RTF min-max':>12s} {'RTF vs fixed':>13s}")
    for mode, name in MODES.items():
        m, p99 = costs[mode]
        print(f"{name:6s} {m:12.1f} {p99:12.1f} {m / costs[0][0]:14.2f} {rtfs[mode]:11.1f} "
              f"{min(runs[mode]):5.1f}-{max(runs[mode]):<6.1f} {ratios[mode]:13.3f}")
    worst = min(ratios[1], ratios[2])
    print(f"adaptation costs {100 * (1 - worst):.1f} % of the fixed controller's RTF (goal: <= 10 %); "
          "RTF vs fixed = median over rounds of the round's ratio")


if __name__ == "__main__":
    main()
