"""Real-time factor of the in-process engine, pure and compiled, beside the two-process lockstep.

    python bench/inprocess.py [--scenario default] [--repeats 5] [--no-compiled] [--profile]
    python bench/inprocess.py --check-only [--check-rounds 5] [--against TREE]

Prints, for the default scenario (100 Hz, MIAC, square waves, load change, onboard log written):
  * the two-process lockstep RTF (``quadsitl run``), the baseline, measured in this run;
  * the in-process engine (``quadsitl run --inprocess``), pure Python: RTF and where an iteration's
    time goes (plant sample, firmware with its hand-over, its control step alone, hand-back and
    command check, physics);
  * the same in the optional compiled build (setup.py: mypyc), built from this tree into a
    temporary directory (about a minute), and a check that its log is byte-identical;
  * ``quadsitl check`` over the shipped scenarios with ``--jobs 1`` and ``--jobs 2`` (the whole
    command's wall time, alternating; with --against, another checkout of the project, e.g.
    ``git worktree add /tmp/base HEAD~1``, alternating with this one round by round);
  * with --profile, the pure engine's top functions by own time (cProfile);
and the ratios. Each figure is the median of --repeats runs, each run in a fresh process.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from gcs_tools.cli import one_blas_thread

one_blas_thread()          # as quadsitl's commands run
ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("simlink", "fc_firmware", "sitl_plant", "gcs_tools")
GOAL_RTF = 150.0

#: one in-process flight with each phase timed (run in a child: --child SCENARIO LOG)
CHILD = r"""
import json, sys, time
from pathlib import Path
from gcs_tools.engine import InProcessFlight
from simlink.process import quiet_gc
flight = InProcessFlight(Path(sys.argv[1]), sys.argv[2], progress_s=1e9)
pc = time.perf_counter_ns
phases = {"sample": 0, "firmware": 0, "command": 0, "physics": 0}
quiet_gc()
start = pc()
while not flight.done:
    a = pc(); out = flight.sample()
    b = pc(); answer = flight.firmware(out)
    c = pc(); flight.command(answer)
    d = pc(); flight.step()
    e = pc()
    phases["sample"] += b - a; phases["firmware"] += c - b; phases["command"] += d - c; phases["physics"] += e - d
wall_ns = pc() - start
flight.fw.close()
n = flight.sim.time_us // flight.scenario.sample_period_us
control = sum(flight.fw.stats.compute_ns) / max(len(flight.fw.stats.compute_ns), 1)
print(json.dumps({"rtf": flight.sim.time_us * 1e3 / wall_ns, "us_per_iteration": wall_ns / n / 1e3,
                  "control_step_us": control / 1e3, **{k + "_us": v / n / 1e3 for k, v in phases.items()}}))
"""


def child_run(tree: Path, scenario: Path, log: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    res = subprocess.run([sys.executable, "-c", CHILD, str(scenario), str(log)], cwd=tree, env=env,
                         capture_output=True, text=True, timeout=600)
    if res.returncode != 0:
        raise SystemExit(f"in-process run failed:\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def two_process_rtf(scenario: Path, log: Path, stats: Path) -> float:
    cmd = [sys.executable, "-m", "gcs_tools.cli", "run", str(scenario), "--log", str(log), "--progress-s", "1e9",
           "--plant-stats", str(stats)]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    if res.returncode != 0:
        raise SystemExit(f"two-process run failed:\n{res.stderr[-2000:]}")
    return json.loads(stats.read_text())["rtf"]


def build_compiled(dest: Path) -> float:
    """Copy the sources to ``dest`` and compile setup.py's modules in place; the build time [s]."""
    for name in PACKAGES:
        shutil.copytree(ROOT / name, dest / name, ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    for name in ("setup.py", "pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, dest / name)
    t0 = time.monotonic()
    res = subprocess.run([sys.executable, "setup.py", "-q", "build_ext", "--inplace"], cwd=dest,
                         env={**os.environ, "QUADSITL_COMPILE": "1"}, capture_output=True, text=True, timeout=1800)
    if res.returncode != 0:
        raise SystemExit(f"compiled build failed:\n{res.stderr[-3000:]}")
    return time.monotonic() - t0


def median_of(runs: list[dict]) -> dict:
    return {k: statistics.median(r[k] for r in runs) for k in runs[0]}


def show(label: str, m: dict) -> None:
    print(f"  {label:9s} RTF {m['rtf']:6.1f}x  {m['us_per_iteration']:6.1f} us/iteration = sample "
          f"{m['sample_us']:5.1f} + firmware {m['firmware_us']:5.1f} (control step {m['control_step_us']:5.1f}) "
          f"+ command {m['command_us']:4.1f} + physics {m['physics_us']:5.1f}")


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="default", help="shipped scenario name (default: default)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-compiled", action="store_true", help="skip the compiled build")
    ap.add_argument("--profile", action="store_true", help="print the pure engine's top functions")
    ap.add_argument("--check-rounds", type=int, default=3, help="rounds of check --jobs 1 / --jobs 2 (0: skip)")
    ap.add_argument("--check-only", action="store_true", help="only the check --jobs 1 / --jobs 2 rounds")
    ap.add_argument("--against", metavar="TREE", type=Path,
                    help="with --check-only: also another checkout of the project, alternating round by round")
    args = ap.parse_args()
    if args.check_only:
        trees = {"this tree": ROOT, **({f"{args.against}": args.against.resolve()} if args.against else {})}
        with tempfile.TemporaryDirectory() as tmp_name:
            check_scaling(max(1, args.check_rounds), Path(tmp_name), trees)
        return 0
    scenario = ROOT / "sitl_plant" / "scenarios" / f"{args.scenario}.toml"
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        compiled = tmp / "compiled"
        if not args.no_compiled:
            print("building the compiled tree (mypyc) ...", flush=True)
            print(f"  built in {build_compiled(compiled):.0f} s", flush=True)
        two, pure, comp = [], [], []
        for k in range(args.repeats):
            print(f"round {k + 1}/{args.repeats} ...", flush=True)
            two.append(two_process_rtf(scenario, tmp / "two.tlog", tmp / "plant.json"))
            pure.append(child_run(ROOT, scenario, tmp / "pure.tlog"))
            if not args.no_compiled:
                comp.append(child_run(compiled, scenario, tmp / "compiled.tlog"))
        base = statistics.median(two)
        print(f"\nscenario {args.scenario}, median of {args.repeats} runs, each in a fresh process")
        print(f"  two-process lockstep (baseline): RTF {base:.1f}x")
        mp = median_of(pure)
        show("pure", mp)
        same = digest(tmp / "pure.tlog") == digest(tmp / "two.tlog")
        print(f"  pure in-process / two-process: {mp['rtf'] / base:.2f}x; log byte-identical: {same}")
        if comp:
            mc = median_of(comp)
            show("compiled", mc)
            same_c = digest(tmp / "compiled.tlog") == digest(tmp / "two.tlog")
            print(f"  compiled / pure: {mc['rtf'] / mp['rtf']:.2f}x; compiled / two-process: {mc['rtf'] / base:.2f}x; "
                  f"log byte-identical: {same_c}")
            print(f"  goal >= {GOAL_RTF:.0f}x on one core: {'met' if mc['rtf'] >= GOAL_RTF else 'NOT met'} "
                  f"(compiled), {'met' if mp['rtf'] >= GOAL_RTF else 'not met'} (pure)")
        if args.check_rounds:
            check_scaling(args.check_rounds, tmp)
        if args.profile:
            profile(scenario, tmp / "prof.tlog")
    return 0


def check_wall_s(jobs: int, out: Path, tree: Path = ROOT) -> float:
    """The whole ``quadsitl check --jobs N`` command's wall time [s], run from ``tree``'s sources."""
    t0 = time.monotonic()
    res = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "check", "--jobs", str(jobs), "--out", str(out)],
                         cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)}, capture_output=True, text=True,
                         timeout=1800)
    wall = time.monotonic() - t0
    if res.returncode != 0:
        raise SystemExit(f"check --jobs {jobs} failed in {tree}:\n{res.stdout[-2000:]}{res.stderr[-2000:]}")
    return wall


def check_scaling(rounds: int, tmp: Path, trees: dict[str, Path] | None = None) -> None:
    trees = trees or {"this tree": ROOT}
    walls: dict[tuple[str, int], list[float]] = {(name, j): [] for name in trees for j in (1, 2)}
    for k in range(rounds):
        print(f"check round {k + 1}/{rounds} ...", flush=True)
        for name, tree in trees.items():
            for j in (1, 2):
                walls[name, j].append(check_wall_s(j, tmp / f"check{j}", tree))
    print(f"\nquadsitl check over the shipped scenarios (whole command, median of {rounds}):")
    for name in trees:
        m1, m2 = statistics.median(walls[name, 1]), statistics.median(walls[name, 2])
        print(f"  {name}: --jobs 1 {m1:.2f} s, --jobs 2 {m2:.2f} s; speed-up {m1 / m2:.2f}x "
              f"(goal >= 1.8x: {'met' if m1 / m2 >= 1.8 else 'NOT met'})")


def profile(scenario: Path, log: Path) -> None:
    import cProfile
    import pstats

    from gcs_tools.engine import InProcessFlight

    flight = InProcessFlight(scenario, str(log), progress_s=1e9)
    prof = cProfile.Profile()
    prof.runcall(flight.run)
    print("\npure engine, top functions by own time (cProfile inflates small calls):")
    pstats.Stats(prof).sort_stats("tottime").print_stats(15)


if __name__ == "__main__":
    sys.exit(main())
