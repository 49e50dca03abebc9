"""Real-time loop jitter, memory over a long lockstep run, and start-up time.

    python bench/realtime.py [--rt-duration 60] [--long-duration 600] [--rt-repeats 1] [--gcs] [--baseline-s S]
                             [--only-idle]

1. Real time, 100 Hz, `quadsitl run default --realtime`: the firmware's sample-period error
   (|wall spacing of consecutive samples - 10 ms|) p50/p99/max and missed samples, on an idle
   machine (--rt-repeats runs, each reported, the median judged) and again with a CPU-bound
   process beside it, at the default scheduling (`--sched auto`: SCHED_FIFO where permitted,
   simlink.sched) and with `--sched normal` as its baseline; and how late the plant sent each
   sample after its instant (its pacing).
   The firmware's compute time per iteration (p50/p99/p99.9/max) beside a baseline measured in
   the same run: a bare Python loop with the same sleep-and-wake pattern (100 Hz, sleep to the
   deadline) doing the same amount of work per wake (pure-Python arithmetic calibrated to the
   firmware's mean compute), so the host's jitter and the code's are told apart.
2. Lockstep, --long-duration simulated seconds (10 min by default): RSS of plant and firmware
   near the start and near the end; the firmware's compute and the plant's physics per sample
   (p99.9, max) and the garbage collector's passes (run in the slack time, simlink.slack_gc).
3. Start-up: wall time from launching `quadsitl run` to its first sample (best of 3).
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from simlink.process import percentiles_us  # noqa: E402

PERIOD_NS = 10_000_000


def burn(stop):
    x = 0
    while not stop.is_set():
        x += 1


def work(n: int) -> float:
    """Pure-Python arithmetic, ``n`` rounds (the baseline's work per wake)."""
    x = 0.0
    for k in range(n):
        x = x * 0.5 + k * 1e-3
    return x


def rounds_for(us: float) -> int:
    """How many rounds of :func:`work` take ``us`` microseconds here (calibrated now)."""
    n = 20_000
    t0 = time.perf_counter_ns()
    work(n)
    return max(1, round(n * us * 1e3 / max(time.perf_counter_ns() - t0, 1)))


def bare_loop(duration: float, work_us: float, hog: bool) -> dict:
    """The baseline: sleep to each 10 ms deadline, then ``work_us`` of work, timed per wake."""
    n = rounds_for(work_us)
    times: list[int] = []
    with hogging(hog):
        start = time.monotonic_ns()
        for k in range(1, round(duration * 1e9 / PERIOD_NS) + 1):
            pause = start + k * PERIOD_NS - time.monotonic_ns()
            if pause > 0:
                time.sleep(pause / 1e9)
            t0 = time.perf_counter_ns()
            work(n)
            times.append(time.perf_counter_ns() - t0)
    return percentiles_us("compute_us", times)


class hogging:
    """A CPU-bound process running inside the block (when ``on``)."""

    def __init__(self, on: bool) -> None:
        self.stop = mp.Event()
        self.hogs = [mp.Process(target=burn, args=(self.stop,))] if on else []

    def __enter__(self) -> None:
        for h in self.hogs:
            h.start()

    def __exit__(self, *exc) -> None:
        self.stop.set()
        for h in self.hogs:
            h.join()


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ground_station(port: int, stop: threading.Event, received: list[int]) -> None:
    """A GCS on UDP ``port``, as QGroundControl keeps one: a HEARTBEAT every second, every message read."""
    from pymavlink import mavutil
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190,
                                      dialect="common")
    next_beat = 0.0
    while not stop.is_set():
        if time.monotonic() >= next_beat:
            next_beat = time.monotonic() + 1.0
            conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        if conn.recv_match(blocking=True, timeout=0.1) is not None:
            received[0] += 1
    conn.close()


def rt_run(duration: float, hog: bool, gcs: bool = False, baseline_s: float | None = None,
           sched: str = "auto") -> dict:
    """A real-time run of the default scenario (with a ground station connected: ``gcs``; ``quadsitl run
    --sched sched``), and the bare loop's baseline for ``baseline_s`` (default: as long; 0: none) after it."""
    with hogging(hog):
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [sys.executable, "-m", "gcs_tools.cli", "run", "default", "--realtime", "--duration",
                   str(duration), "--log", f"{tmp}/r.tlog", "--fc-stats", f"{tmp}/f.json", "--plant-stats",
                   f"{tmp}/p.json", "--progress-s", "1e9", "--no-expect", "--sched", sched]
            stop, received = threading.Event(), [0]
            station = None
            if gcs:
                port = free_udp_port()
                cmd += ["--gcs", "--gcs-remote-port", str(port), "--gcs-port", str(free_udp_port()),
                        "--api-remote-port", str(free_udp_port()), "--api-port", str(free_udp_port())]
                station = threading.Thread(target=ground_station, args=(port, stop, received), daemon=True)
                station.start()
            try:
                subprocess.run(cmd, cwd=ROOT, capture_output=True, check=True)
            finally:
                stop.set()
                if station is not None:
                    station.join()
            f = json.loads(Path(f"{tmp}/f.json").read_text())
            p = json.loads(Path(f"{tmp}/p.json").read_text())
    return {"p50": f["period_error_us_p50"], "p99": f["period_error_us_p99"], "max": f["period_error_us_max"],
            "missed": f["missed_samples"], "late": p["missed_commands"], "overruns": f["overruns"],
            "send": (p["send_late_us_p50"], p["send_late_us_p99"], p["send_late_us_max"]), "fc": f,
            "gcs_messages": received[0] if gcs else None, "sched": (f["sched"], p["sched"]),
            "baseline": bare_loop(duration if baseline_s is None else baseline_s, f["compute_us_mean"], hog)
            if baseline_s != 0 else None}


def tail(stats: dict, name: str) -> str:
    """``p50/p99/p99.9/max`` of ``name`` in a statistics file, in ms."""
    return "/".join(f"{stats[f'{name}_{k}'] / 1e3:.3f}" for k in ("p50", "p99", "p999", "max")) + " ms"


def rss_mib(pid: int) -> float:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def long_run(duration: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "run", "default", "--duration", str(duration),
                                 "--log", f"{tmp}/l.tlog", "--progress-s", "1e9", "--plant-stats", f"{tmp}/p.json",
                                 "--fc-stats", f"{tmp}/f.json"],
                                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        lines: list[str] = []
        threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True).start()
        while not any("first sample" in ln for ln in lines):
            time.sleep(0.05)
        time.sleep(2.0)
        kids = [int(p) for p in subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True,
                                               text=True).stdout.split()]
        names = {k: ("plant" if "sitl_plant" in open(f"/proc/{k}/cmdline").read() else "fc") for k in kids}
        start = {k: rss_mib(k) for k in kids}
        end = dict(start)
        t0 = time.monotonic()
        while proc.poll() is None:
            for k in kids:
                try:
                    rss = rss_mib(k)
                except FileNotFoundError:
                    continue
                if rss > 0:             # an exiting (zombie) process has no VmRSS any more
                    end[k] = rss
            time.sleep(0.5)
        plant = json.loads(Path(f"{tmp}/p.json").read_text())
        log_mb = Path(f"{tmp}/l.tlog").stat().st_size / 2**20
        return {"rss": {names[k]: (start[k], end[k]) for k in kids}, "wall_s": time.monotonic() - t0,
                "rtf": plant["rtf"], "log_mib": log_mb, "plant": plant, "fc": json.loads(Path(f"{tmp}/f.json").read_text())}


def startup() -> float:
    best = 1e9
    for _ in range(3):
        t0 = time.monotonic()
        proc = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "run", "fig4", "--duration", "0.5", "--log",
                                 "/dev/null", "--progress-s", "1e9"], cwd=ROOT, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
        for line in proc.stderr:
            if "first sample" in line:
                best = min(best, time.monotonic() - t0)
                break
        proc.wait()
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rt-duration", type=float, default=60.0)
    ap.add_argument("--long-duration", type=float, default=600.0)
    ap.add_argument("--rt-repeats", type=int, default=1, help="idle real-time runs (each reported; the median p99 judged)")
    ap.add_argument("--gcs", action="store_true",
                    help="a ground station connected in the idle real-time runs (HEARTBEAT every second, every message read)")
    ap.add_argument("--baseline-s", type=float, help="the bare loop's duration (default: --rt-duration)")
    ap.add_argument("--only-idle", action="store_true", help="only part 1, the idle real-time runs")
    a = ap.parse_args()
    print(f"[1/4] real time, idle{', a GCS connected' if a.gcs else ''}, {a.rt_duration:g} s x {a.rt_repeats} ...",
          flush=True)
    idles = sorted((rt_run(a.rt_duration, False, a.gcs, a.baseline_s) for _ in range(a.rt_repeats)),
                   key=lambda r: r["p99"])
    idle = idles[len(idles) // 2]
    busy = busy_normal = lr = st = None
    if not a.only_idle:
        print(f"[2/4] real time beside a CPU-bound process, {a.rt_duration:g} s, at the default --sched auto, then "
              "with --sched normal ...", flush=True)
        busy = rt_run(a.rt_duration, True, baseline_s=a.baseline_s)
        busy_normal = rt_run(a.rt_duration, True, baseline_s=0, sched="normal")
        print(f"[3/4] lockstep, {a.long_duration:g} simulated s ...", flush=True)
        lr = long_run(a.long_duration)
        print("[4/4] start-up ...", flush=True)
        st = startup()
    print()
    rows = [*((f"idle {k + 1}", r) for k, r in enumerate(idles)),
            *([("with CPU hog", busy), ("hog, normal", busy_normal)] if busy and busy_normal else [])]
    for name, r in rows:
        print(f"real time {name:13s} period error p50 {r['p50'] / 1e3:.3f} ms  p99 {r['p99'] / 1e3:.3f} ms  "
              f"max {r['max'] / 1e3:.3f} ms  missed samples {r['missed']}  late commands {r['late']}  "
              f"overruns {r['overruns']}; plant sent its samples late by p50/p99/max "
              + "/".join(f"{v / 1e3:.3f}" for v in r["send"]) + f" ms; scheduler firmware/plant {'/'.join(r['sched'])}")
        f = r["fc"]
        print(f"  firmware compute p50/p99/p99.9/max {tail(f, 'compute_us')} (mean {f['compute_us_mean']:.0f} us; "
              f"{f['compute_over_500us']} over 0.5 ms, {f['compute_over_2000us']} over 2 ms; gc passes "
              f"{f['gc_gen0_passes']}+{f['gc_gen1_passes']}, longest {f['gc_us_max'] / 1e3:.3f} ms, after the answer)")
        if r["baseline"] is not None:
            print(f"  baseline: bare loop, same wake pattern and work   {tail(r['baseline'], 'compute_us')}")
        if r["gcs_messages"] is not None:
            print(f"  ground station: {r['gcs_messages']} messages received")
    fi = idle["fc"]
    print(f"goal: idle real-time firmware compute max <= 2 ms and p99.9 <= 0.5 ms: {fi['compute_us_max'] / 1e3:.3f} / "
          f"{fi['compute_us_p999'] / 1e3:.3f} ms "
          f"{'met' if fi['compute_us_max'] <= 2000 and fi['compute_us_p999'] <= 500 else 'not met'}")
    print(f"goal: real-time p99 <= 0.5 ms idle (median of {len(idles)} runs: {idle['p99'] / 1e3:.3f} ms): "
          f"{'met' if idle['p99'] <= 500 and idle['missed'] == 0 else 'not met'}")
    if busy is not None and busy_normal is not None:
        print(f"goal: beside a CPU-bound process 0 missed samples and p99 <= 1 ms: {busy['missed']} missed, p99 "
              f"{busy['p99'] / 1e3:.3f} ms {'met' if busy['missed'] == 0 and busy['p99'] <= 1000 else 'not met'} "
              f"(scheduler {'/'.join(busy['sched'])}); with --sched normal {busy_normal['missed']} missed, p99 "
              f"{busy_normal['p99'] / 1e3:.3f} ms (ratio {busy['p99'] / max(busy_normal['p99'], 1):.2f})")
    if lr is None:
        return
    for name, (s0, s1) in sorted(lr["rss"].items()):
        print(f"lockstep {a.long_duration:g} s: {name:5s} RSS start {s0:.1f} MiB, end {s1:.1f} MiB "
              f"(growth {s1 - s0:+.1f} MiB)")
    print(f"lockstep {a.long_duration:g} s took {lr['wall_s']:.0f} s wall (RTF {lr['rtf']:.1f}), log {lr['log_mib']:.1f} MiB")
    f, p = lr["fc"], lr["plant"]
    print(f"lockstep {a.long_duration:g} s: firmware compute p50/p99/p99.9/max {tail(f, 'compute_us')}; plant physics "
          f"{tail(p, 'physics_us')}; gc passes firmware {f['gc_gen0_passes']}+{f['gc_gen1_passes']} (longest "
          f"{f['gc_us_max'] / 1e3:.3f} ms), plant {p['gc_gen0_passes']}+{p['gc_gen1_passes']} (longest "
          f"{p['gc_us_max'] / 1e3:.3f} ms), in the slack time")
    print(f"start-up: quadsitl run to first sample {st:.2f} s (goal <= 2 s)")
    print(f"goal: lockstep plant physics max <= 2 ms and p99.9 <= 0.5 ms: {p['physics_us_max'] / 1e3:.3f} / "
          f"{p['physics_us_p999'] / 1e3:.3f} ms "
          f"{'met' if p['physics_us_max'] <= 2000 and p['physics_us_p999'] <= 500 else 'not met'}")


if __name__ == "__main__":
    main()
