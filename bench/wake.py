"""What a loop iteration costs after a sleep: the same in-process iteration back to back and after each wake.

    python bench/wake.py [--rounds 300] [--sleeps-ms 1 2 5 9] [--no-compiled | --compiled-tree DIR]

A real-time loop sleeps most of its period (the firmware waits ~9 ms for the next sample at 100 Hz)
and then runs one iteration. This bench measures what that pattern does to the CPU time of the
iteration itself, apart from sockets, processes and scheduling: one process flies the default
scenario in the in-process engine (plant sample, firmware with its hand-over and log record,
command, physics: the work of one vehicle's period) and times each iteration's CPU
(``time.thread_time_ns``)

  * back to back (no sleep), the lockstep pattern: the last of four iterations in a row;
  * after sleeps of --sleeps-ms, the real-time pattern: ``sleep``, then four iterations one after
    the other, each timed (#1 is what a real-time loop pays every period; #2-#4 show how fast the
    cost falls back once the loop runs again);

the sleep lengths (0 included) interleaved round by round, in an order rotated each round, so a
drift of the machine's speed or of the flight's phase falls on every one alike,

for the pure-Python tree and the compiled build (mypyc, built from this tree into a temporary
directory like bench/inprocess.py does, or taken from --compiled-tree), each in a fresh process.
The baseline, in the same run: a bare loop of pure-Python arithmetic (a small footprint: one
function, two floats) timed the same way and interleaved with the iterations, so a host that slows all code after a sleep
is told apart from one that slows code in proportion to what it touches.
Prints p50 figures [us] and the ratios against back to back.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from inprocess import build_compiled  # noqa: E402

#: run in a child (fresh process): argv = scenario, log, rounds, sleeps in ms...; prints one JSON line
CHILD = r"""
import json, statistics, sys, time
from pathlib import Path
from gcs_tools.engine import InProcessFlight
from simlink.process import quiet_gc
scenario, log, rounds, sleeps = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3]), [float(s) / 1e3 for s in sys.argv[4:]]
AFTER = 4           # iterations timed after each wake
WARM = 100          # iterations before any timing

def arithmetic():
    x = 0.0
    for k in range(3000):
        x = x * 0.5 + k * 1e-3
    return x

def measure(kinds, sleeps_s, n):
    # CPU of n calls in a row after each sleep (0: none), per kind; the (kind, sleep) pairs interleaved
    # round by round, in an order rotated each round: a drift of the machine's speed or of the flight's
    # phase falls on every pair alike
    pairs = [(kind, s) for kind in kinds for s in sleeps_s]
    per = {pair: [[] for _ in range(n)] for pair in pairs}
    for r in range(rounds):
        for kind, sleep_s in pairs[r % len(pairs):] + pairs[:r % len(pairs)]:
            fn = kinds[kind]
            for _ in range(n):            # warm: whatever ran before (the other kind, a sleep) is behind
                fn()
            if sleep_s:
                time.sleep(sleep_s)
            for j in range(n):
                t0 = time.thread_time_ns()
                fn()
                per[kind, sleep_s][j].append(time.thread_time_ns() - t0)
    return {kind: {f"{s * 1e3:g}": [statistics.median(v) / 1e3 for v in per[kind, s]] for s in sleeps_s}
            for kind in kinds}

duration_s = (WARM + rounds * 2 * AFTER * (1 + len(sleeps))) / 100 + 1
flight = InProcessFlight(scenario, log, progress_s=1e9, duration_s=duration_s)
quiet_gc()
def iteration():
    flight.fly_one_period()
for _ in range(WARM):
    iteration()
    arithmetic()
res = measure({"iteration": iteration, "arithmetic": arithmetic}, [0.0, *sleeps], AFTER)
flight.fw.close()
print(json.dumps(res))
"""


def child(tree: Path, scenario: Path, log: Path, rounds: int, sleeps: list[float]) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    res = subprocess.run([sys.executable, "-c", CHILD, str(scenario), str(log), str(rounds),
                          *(f"{s:g}" for s in sleeps)], cwd=tree, env=env, capture_output=True, text=True, timeout=1200)
    if res.returncode != 0:
        raise SystemExit(f"the measuring child failed:\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def show(build: str, res: dict) -> None:
    for what in ("iteration", "arithmetic"):
        rows = res[what]
        base = rows["0"][-1]       # the last of the calls in a row without a sleep: the steady state
        print(f"  {build:8s} {what:10s} back to back {base:6.0f} us (the {len(rows['0'])}th in a row)")
        for sleep_ms, per in rows.items():
            if sleep_ms == "0":
                continue
            after = "  ".join(f"#{j + 1} {v:5.0f} us" for j, v in enumerate(per))
            print(f"  {'':8s} {'':10s} after {sleep_ms:>3s} ms asleep: {after}   #1 / back to back {per[0] / base:4.1f}x")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=300, help="wakes per sleep length")
    ap.add_argument("--sleeps-ms", type=float, nargs="+", default=[1.0, 2.0, 5.0, 9.0])
    ap.add_argument("--no-compiled", action="store_true", help="only the pure-Python tree")
    ap.add_argument("--compiled-tree", type=Path, help="a compiled tree already built (skips the build)")
    a = ap.parse_args()
    if a.rounds < 10 or any(s <= 0 for s in a.sleeps_ms):
        ap.error("--rounds must be >= 10 and every --sleeps-ms > 0")
    scenario = ROOT / "sitl_plant" / "scenarios" / "default.toml"
    print(f"machine: {os.cpu_count()} cores; {a.rounds} wakes per sleep length; p50 CPU time per iteration",
          flush=True)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        trees = {"pure": ROOT}
        if a.compiled_tree:
            trees["compiled"] = a.compiled_tree.resolve()
        elif not a.no_compiled:
            print("building the compiled tree (mypyc) ...", flush=True)
            print(f"  built in {build_compiled(tmp / 'compiled'):.0f} s", flush=True)
            trees["compiled"] = tmp / "compiled"
        results = {}
        for build, tree in trees.items():
            print(f"measuring {build} ...", flush=True)
            results[build] = child(tree, scenario, tmp / f"{build}.tlog", a.rounds, a.sleeps_ms)
        print()
        for build, res in results.items():
            show(build, res)
        if "compiled" in results:
            longest = f"{max(a.sleeps_ms):g}"
            p, c = results["pure"]["iteration"], results["compiled"]["iteration"]
            print(f"compiled / pure, CPU per iteration: back to back {c['0'][-1] / p['0'][-1]:.2f}; "
                  f"after {longest} ms asleep {c[longest][0] / p[longest][0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
