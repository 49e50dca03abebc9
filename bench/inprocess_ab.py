"""The in-process engine's speed on this tree beside another checkout's (a baseline commit), in one run.

    python bench/inprocess_ab.py BASELINE_DIR [--scenarios default flight est_hover] [--duration 20] [--repeats 3]

For each scenario, alternately in fresh child processes of this interpreter: fly it for
``--duration`` simulated seconds with the in-process engine (log kept in memory) from this tree and
from ``BASELINE_DIR`` (e.g. ``git worktree add /tmp/base <commit>``); the best of ``--repeats`` per
tree (the least disturbed by the machine's other work), the real-time factor of each and the ratio
this tree / baseline.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHILD = """
import sys, time
sys.path.insert(0, {root!r})
from gcs_tools.cli import one_blas_thread; one_blas_thread()
from pathlib import Path
from gcs_tools.engine import fly_to_memory
path = Path({root!r}) / "sitl_plant" / "scenarios" / "{name}.toml"
fly_to_memory(path, duration_s=1.0)
t = time.perf_counter(); fly_to_memory(path, duration_s={duration}); print(time.perf_counter() - t)
"""


def wall_s(root: Path, name: str, duration: float) -> float:
    out = subprocess.run([sys.executable, "-c", CHILD.format(root=str(root), name=name, duration=duration)],
                         capture_output=True, text=True, cwd=root, check=True).stdout
    return float(out.split()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("baseline", type=Path)
    ap.add_argument("--scenarios", nargs="+", default=["default", "flight", "est_hover"])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args(argv)
    for name in a.scenarios:
        best = {"this": float("inf"), "baseline": float("inf")}
        for k in range(a.repeats):
            print(f"[{k + 1}/{a.repeats}] {name}", file=sys.stderr, flush=True)
            best["this"] = min(best["this"], wall_s(ROOT, name, a.duration))
            best["baseline"] = min(best["baseline"], wall_s(a.baseline.resolve(), name, a.duration))
        rtf = {k: a.duration / v for k, v in best.items()}
        print(f"{name:12s} this {rtf['this']:6.1f} x   baseline {rtf['baseline']:6.1f} x   "
              f"ratio {rtf['this'] / rtf['baseline']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
