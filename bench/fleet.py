"""Fleet capacity in real time, per-process CPU and memory, and zenoh latency of the inertia stream.

    python bench/fleet.py [--duration 60] [--sizes 1 2 4 8 12 16] [--sched auto|fifo|normal] [--baseline-s 20] [--inprocess]

For each fleet size N (until one fails, or all with --keep-going): `quadsitl run default --instances N --realtime` for
--duration simulated (= wall) seconds, with GCS links and one zenoh bridge for all vehicles;
with --inprocess, `quadsitl run ... --inprocess` (the vehicles in one process per eight, at most
one per core; a late command there is a sample whose answer and step ended after the next sample
was due, from the run's "done:" line).
A size passes with zero missed samples (no gap in the samples each firmware processed,
`missed_samples`) and the run's own verdict (every vehicle's expectations, none lost). Reported
beside it, stricter: commands that reached the plant after the end of their 10 ms period
(`missed_commands`, the plant then held the previous command for that period), and the largest
size that also kept them at 1 % or below with no vehicle lost. ``--sched`` is `quadsitl run`'s (auto: the normal
scheduler for a fleet; fifo: SCHED_FIFO where permitted).
The boot (every vehicle built: all plants listening, all firmwares connected) is measured apart:
the flight starts at the GO, the supervisor's line "N vehicles built in X s; flying" (a tree
that boots the vehicles one after the other: its last "first sample" line). CPU [% of one core]
and RSS are read from /proc over the flight, from 1 s after the GO to shortly before its end.
The zenoh latency is publish (bridge) to receive (a subscriber in this process), from wall stamps
the bridge adds. The baseline, in the same run: what one vehicle's plant and firmware take flying
alone (the N=1 size, or a --baseline-s flight first), and each size's demand at that cost
(N x it + the bridge) beside the machine's cores: a fleet whose demand is above them cannot keep
real time here, whatever the scheduler.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from simlink import sched  # noqa: E402
from gcs_tools.run import LATE_FRACTION_KEPT  # noqa: E402
CLK = os.sysconf("SC_CLK_TCK")


def vehicle_cpu(r: dict) -> float:
    """A vehicle's CPU [% of a core] in run_fleet's result ``r``: its plant's and its firmware's (the
    per-process averages), or in process its share of all the engine processes took."""
    pp = r["per_process"]
    return pp["plant"][0] + pp["fc"][0] + r["engine_cpu_pct"] / r["n"]


#: an in-process real-time run's "done:" line: its late periods, late samples and stalls
DONE_COUNTS = re.compile(r"late periods (\d+) of (\d+)[^,]*, late samples (\d+) of (\d+), stalls (\d+)")


def late_samples(lines: list[str]) -> int | None:
    """The late samples an in-process real-time run counted (its "done:" line), None without one."""
    found = next((m for m in map(DONE_COUNTS.search, lines) if m), None)
    return int(found.group(3)) if found else None


def present(per_process: dict) -> list[str]:
    """The kinds of process a run had (plant and fc, or engine; the bridge)."""
    return [k for k in ("plant", "fc", "engine", "bridge") if per_process[k][1]]


def cpu_parts(per_process: dict) -> str:
    return " + ".join(f"{k} {per_process[k][0]:.1f} %" for k in present(per_process) if k != "bridge")


def proc_sample(pid: int) -> tuple[float, int, str]:
    """(cpu seconds, RSS bytes, name) of a live process."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    cpu = (int(fields[11]) + int(fields[12])) / CLK
    rss = 0
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                rss = int(line.split()[1]) * 1024
    with open(f"/proc/{pid}/cmdline", "rb") as f:
        cmd = f.read().split(b"\0")
    name = ("plant" if b"sitl_plant.main" in cmd else "fc" if b"fc_firmware.main" in cmd
            else "engine" if b"--inprocess" in cmd else "bridge")
    return cpu, rss, name


def children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [int(p) for p in out]


def flying(lines: list[str], n: int, inprocess: bool = False) -> bool:
    """The fleet flies: the supervisor's GO line (every vehicle built), or in a tree that boots the
    vehicles one after the other the n-th vehicle's first sample; in process the n-th vehicle's
    line (they fly once all are built)."""
    if inprocess:
        return sum("in-process, real time" in ln for ln in lines) >= n
    return any("vehicles built in" in ln for ln in lines) or sum("first sample" in ln for ln in lines) >= n


def run_fleet(n: int, duration: float, base: int, scheduler: str = "auto", inprocess: bool = False) -> dict:
    import zenoh
    from gcs_tools.bridge import zenoh_config
    with tempfile.TemporaryDirectory() as tmp:
        zport = base + 900
        t_launch = time.monotonic()
        verdict = Path(tmp) / "verdict.txt"              # the run's expectations table (its stdout)
        with open(verdict, "w") as out:                 # the child keeps its own descriptor
            mode = ["--inprocess"] if inprocess else ["--plant-stats", f"{tmp}/p.json", "--sched", scheduler]
            run = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "run", "default", "--instances", str(n),
                                    "--realtime", "--duration", str(duration), "--gcs", "--gcs-remote-port", str(base),
                                    "--api-remote-port", str(base + 100), "--gcs-port", str(base + 200),
                                    "--api-port", str(base + 300), *mode,
                                    "--log", f"{tmp}/f.tlog", "--fc-stats", f"{tmp}/f.json",
                                    "--progress-s", "1e9"], cwd=ROOT, stdout=out, stderr=subprocess.PIPE,
                                   text=True)
        urls = [x for i in range(n) for x in ("--url", f"udpin:127.0.0.1:{base + i}")]
        bridge = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "bridge", *urls, "--zenoh-listen",
                                   f"tcp/127.0.0.1:{zport}", "--stamp-wall"], cwd=ROOT,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        lines: list[str] = []
        threading.Thread(target=lambda: lines.extend(run.stderr), daemon=True).start()
        deadline = time.monotonic() + 120
        while not flying(lines, n, inprocess) and time.monotonic() < deadline and run.poll() is None:
            time.sleep(0.05)
        t_go = time.monotonic()
        boot_s = t_go - t_launch
        lat = []
        session = zenoh.open(zenoh_config("peer", [], [f"tcp/127.0.0.1:{zport}"]))
        sub = session.declare_subscriber(
            "quadsitl/*/inertia", lambda s: lat.append(time.time_ns() - json.loads(s.payload.to_string())["pub_wall_ns"]))
        t_start = time.monotonic()
        first = {}
        time.sleep(1.0)
        pids = children(run.pid) + [run.pid, bridge.pid]
        for pid in pids:
            try:
                first[pid] = proc_sample(pid)
            except FileNotFoundError:
                pass
        t_first = time.monotonic()
        time.sleep(max(t_go + duration - 1.5 - time.monotonic(), 0.5))      # the CPU window: the flight
        last = {}
        for pid in first:
            try:
                last[pid] = proc_sample(pid)
            except FileNotFoundError:
                pass
        span = time.monotonic() - t_first
        run.wait(timeout=duration + 120)
        if run.returncode != 0:
            failed = [ln for ln in verdict.read_text().splitlines() if "FAIL" in ln]
            print("".join(ln for ln in lines[-30:] if "done:" not in ln) + "\n".join(failed), file=sys.stderr)
        sub.undeclare()
        session.close()
        bridge.terminate()
        bridge.wait()
        per: dict[str, list] = {"plant": [], "fc": [], "engine": [], "bridge": []}
        for pid, (cpu1, rss, name) in last.items():
            if name != "bridge" or pid == bridge.pid:          # not the two-process run's supervisor
                per[name].append((100.0 * (cpu1 - first[pid][0]) / span, rss))
        fc = [json.loads(Path(f"{tmp}/f-{k + 1}.json" if n > 1 else f"{tmp}/f.json").read_text()) for k in range(n)]
        if inprocess:       # a late sample in process: its answer and step ended after the next sample was due
            counted = late_samples(lines)
            late = n * int(duration * 100) if counted is None else counted
        else:
            plant = [json.loads(Path(f"{tmp}/p-{k + 1}.json" if n > 1 else f"{tmp}/p.json").read_text())
                     for k in range(n)]
            late = sum(p["missed_commands"] for p in plant)
        lat.sort()
        return {
            "n": n, "ok": run.returncode == 0, "lost": sum("error: vehicle" in ln for ln in lines),
            "missed_commands": late,
            "missed_samples": sum(f["missed_samples"] for f in fc),
            "per_process": {k: (sum(c for c, _ in v) / len(v) if v else 0.0, max((r for _, r in v), default=0))
                            for k, v in per.items()},
            "total_cpu_pct": sum(c for v in per.values() for c, _ in v),
            "engine_cpu_pct": sum(c for c, _ in per["engine"]), "engine_processes": len(per["engine"]),
            "latency_ms": (lat[len(lat) // 2] / 1e6, lat[int(0.99 * len(lat))] / 1e6, len(lat)) if lat else None,
            "fc_p99_us": max(f["compute_us_p99"] for f in fc), "elapsed": time.monotonic() - t_start, "boot_s": boot_s,
        }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=60.0, help="real-time seconds each fleet flies")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 2, 4, 8, 12, 16], help="fleet sizes, in order")
    ap.add_argument("--keep-going", action="store_true", help="fly every size, also after one failed")
    ap.add_argument("--sched", choices=sched.CHOICES, default="auto", help="quadsitl run's --sched")
    ap.add_argument("--inprocess", action="store_true",
                    help="fly in process (quadsitl run --inprocess --realtime: a process per 8 vehicles, "
                         "at most one per core), not two processes per vehicle")
    ap.add_argument("--baseline-s", type=float, default=20.0,
                    help="the one-vehicle flight that measures what a vehicle needs alone, when --sizes has no 1")
    a = ap.parse_args()
    if a.baseline_s <= 0 or a.duration <= 0 or any(n < 1 for n in a.sizes):
        ap.error("--duration and --baseline-s must be > 0, every size >= 1")
    cores = os.cpu_count() or 1
    mode = ("in process (quadsitl run --inprocess: a process per 8 vehicles, at most one per core)" if a.inprocess
            else f"two processes a vehicle, --sched {a.sched}")
    print(f"machine: {cores} cores; real time, {a.duration:g} s per fleet size, {mode}", flush=True)
    alone = None          # CPU [% of a core] one vehicle's plant and firmware take when it flies alone
    if 1 not in a.sizes:
        print(f"[baseline] one vehicle alone, {a.baseline_s:g} s ...", flush=True)
        r = run_fleet(1, a.baseline_s, 24550, a.sched, a.inprocess)
        pp, alone = r["per_process"], vehicle_cpu(r)
        print(f"  a vehicle alone: {cpu_parts(pp)} = {alone:.1f} % of a core", flush=True)
    best = best_strict = 0
    for n in a.sizes:
        print(f"[N={n}] flying ...", flush=True)
        r = run_fleet(n, a.duration, 24550 + 20 * n, a.sched, a.inprocess)
        pp = r["per_process"]
        if n == 1:
            alone = vehicle_cpu(r)
        lat = r["latency_ms"]
        passed = r["ok"] and r["missed_samples"] == 0
        samples = n * int(a.duration * 100)
        print(f"  N={n:2d} {'PASS' if passed else 'FAIL'} (boot {r['boot_s']:.1f} s, then the flight:) missed samples "
              f"{r['missed_samples']}, late commands {r['missed_commands']} of {samples} "
              f"({100 * r['missed_commands'] / samples:.2f} %), vehicles lost {r['lost']}, "
              f"the run's verdict {'PASS' if r['ok'] else 'FAIL'} (expectations); CPU total {r['total_cpu_pct']:.0f} % of a core; per process: "
              + ", ".join(f"{k} {pp[k][0]:.1f} % / {pp[k][1] / 2**20:.0f} MiB" if k != "engine" else
                          f"engine {r['engine_cpu_pct']:.1f} % in {r['engine_processes']} processes / "
                          f"{pp[k][1] / 2**20:.0f} MiB at most" for k in present(pp)) + "; "
              + (f"zenoh latency p50 {lat[0]:.2f} ms p99 {lat[1]:.2f} ms ({lat[2]} samples)" if lat else "no zenoh samples"),
              flush=True)
        if alone is not None and n > 1 and not a.inprocess:   # the fleet's need if each vehicle ran as alone
            print(f"       demand at a vehicle's cost alone: {n} x {alone:.1f} % + the bridge {pp['bridge'][0]:.1f} % = "
                  f"{n * alone + pp['bridge'][0]:.0f} % of the {100 * cores} % this machine has", flush=True)
        if passed:
            best = max(best, n)
            if r["missed_commands"] <= LATE_FRACTION_KEPT * samples and r["lost"] == 0:
                best_strict = max(best_strict, n)
        elif not a.keep_going:
            break
    print(f"largest real-time fleet with zero missed samples: {best} (goal >= 8); "
          f"with late commands <= 1 % and no vehicle lost too: {best_strict} (goal 16)")
    if alone is not None and alone > 0 and not a.inprocess:
        print(f"at a vehicle's cost alone ({alone:.1f} % of a core) this machine carries at most "
              f"{int(100 * cores // alone)} vehicles (an upper bound: all {100 * cores} % of the cores, nothing for the "
              f"bridge; the queueing makes commands late well before it)")


if __name__ == "__main__":
    main()
