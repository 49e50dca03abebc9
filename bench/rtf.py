"""Lockstep real-time factor of the two-process SITL, with baselines measured in the same run.

    python bench/rtf.py [--duration 60] [--round-trips 5000] [--repeats 3] [--load-duration 20] [--load-repeats 2]

Prints:
  * the project's lockstep RTF at the defaults (the default scenario: 100 Hz, MIAC on, square
    waves, load change; simulated s per wall s), per-iteration firmware compute time and plant
    physics time, and the MAVLink share of an iteration (encode + decode of the three plant-link
    messages, measured in-process, with pymavlink's generic path and with the project's);
  * a bare pymavlink ping-pong between two processes over loopback TCP with the same three
    messages (HIL_SENSOR + HIL_STATE_QUATERNION one way, HIL_ACTUATOR_CONTROLS back);
  * a bare-socket ping-pong of the same byte counts, blocking and polling (the project polls for
    its lockstep peer when each process has a core: `quadsitl run --spin-us`);
  * the project again with --spin-us 0 (block at once) and --spin-us 2000 (the former fixed
    default: poll 2 ms, then block);
  * the project on a flight with position control on (the shipped ``flight`` scenario: take-off,
    goto legs under the position loops, MIAC inside), beside the attitude-only figure;
  * the waiting beside other work: the project at its default (--spin-us auto), blocking
    (--spin-us 0) and spinning a fixed 2 ms, idle and beside 1 and 2 CPU-bound processes that the
    bench starts itself (--load-duration simulated s, --load-repeats interleaved rounds);
and the ratios, so the figure holds on a noisy machine.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
from contextlib import contextmanager
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

ROOT = Path(__file__).resolve().parents[1]
PERIOD_S = 0.01


def messages():
    sensor = mavlink2.MAVLink_hil_sensor_message(1, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4, 1013.0, 0, 488, 15,
                                                 0x1FFF, 0)
    state = mavlink2.MAVLink_hil_state_quaternion_message(1, [1, 0, 0, 0], 0.1, 0.2, 0.3, 473977420, 85455940, 488000,
                                                          0, 0, 0, 0, 0, 0, 0, -1000)
    ctrl = mavlink2.MAVLink_hil_actuator_controls_message(1, [0.5] * 16, 128, 1)
    return sensor, state, ctrl


def _recv(sock: socket.socket) -> bytes:
    """The next bytes: blocking, or polling when the socket is non-blocking (mode raw-poll)."""
    while True:
        try:
            return sock.recv(4096)
        except BlockingIOError:
            pass


def _echo_server(port_q, mode, n):
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port_q.put(srv.getsockname()[1])
    conn, _ = srv.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    conn.setblocking(mode != "raw-poll")
    mav = mavlink2.MAVLink(None, 1, 51)
    sensor, state, ctrl = messages()
    if mode == "mavlink":
        peer = mavlink2.MAVLink(None, 1, 1)
        for _ in range(n):
            conn.sendall(sensor.pack(mav) + state.pack(mav))
            got = False
            while not got:
                for m in peer.parse_buffer(_recv(conn)) or []:
                    got = got or m.get_type() == "HIL_ACTUATOR_CONTROLS"
    else:
        out = sensor.pack(mav) + state.pack(mav)
        n_back = len(ctrl.pack(mav))
        for _ in range(n):
            conn.sendall(out)
            got = 0
            while got < n_back:
                got += len(_recv(conn))
    conn.close()


def ping_pong(mode: str, n: int) -> float:
    """Round trips per second between two processes on loopback TCP (mode mavlink, raw or raw-poll)."""
    q = mp.Queue()
    p = mp.Process(target=_echo_server, args=(q, mode, n))
    p.start()
    sock = socket.create_connection(("127.0.0.1", q.get()))
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    sock.setblocking(mode != "raw-poll")
    mav = mavlink2.MAVLink(None, 1, 1)
    parser = mavlink2.MAVLink(None, 1, 51)
    _, _, ctrl = messages()
    out_raw = ctrl.pack(mav)
    n_in = len(messages()[0].pack(mav)) + len(messages()[1].pack(mav))
    t0 = time.perf_counter()
    for _ in range(n):
        if mode == "mavlink":
            seen = 0
            while seen < 2:
                seen += len(parser.parse_buffer(_recv(sock)) or [])
            sock.sendall(ctrl.pack(mav))
        else:
            got = 0
            while got < n_in:
                got += len(_recv(sock))
            sock.sendall(out_raw)
    dt = time.perf_counter() - t0
    sock.close()
    p.join()
    return n / dt


def mavlink_cost_us(n: int = 3000) -> tuple[float, float]:
    """In-process cost of one iteration's plant-link MAVLink work (pack 3 messages and parse them):
    pymavlink's generic path, and the project's (``simlink.framing.pack`` + ``Framer``)."""
    from simlink.framing import Framer, new_mav, pack
    mav = mavlink2.MAVLink(None, 1, 1)
    parser = mavlink2.MAVLink(None, 1, 51)
    sensor, state, ctrl = messages()
    t0 = time.perf_counter()
    for _ in range(n):
        parser.parse_buffer(sensor.pack(mav) + state.pack(mav))
        parser.parse_buffer(ctrl.pack(mav))
    generic = (time.perf_counter() - t0) / n * 1e6
    mav, framer = new_mav(1, 1), Framer(new_mav(1, 51))
    t0 = time.perf_counter()
    for _ in range(n):
        framer.feed(pack(sensor, mav) + pack(state, mav))
        framer.feed(pack(ctrl, mav))
    return generic, (time.perf_counter() - t0) / n * 1e6


def burn(stop) -> None:
    """A CPU-bound process (the other work on the machine)."""
    x = 0
    while not stop.is_set():
        x += 1


@contextmanager
def busy(n: int):
    """``n`` CPU-bound processes running while the block runs."""
    stop = mp.Event()
    hogs = [mp.Process(target=burn, args=(stop,), daemon=True) for _ in range(n)]
    for h in hogs:
        h.start()
    try:
        yield
    finally:
        stop.set()
        for h in hogs:
            h.join()


WAITS = {"auto": [], "block": ["--spin-us", "0"], "fixed 2000 us": ["--spin-us", "2000"]}


def beside_load(scenario: str, duration: float, repeats: int) -> dict[int, dict[str, list[dict]]]:
    """{busy processes: {wait: [run, ...]}} for 0, 1, 2 CPU-bound processes beside the flight, the
    waits interleaved within each round (the same minute for each)."""
    out: dict[int, dict[str, list[dict]]] = {n: {w: [] for w in WAITS} for n in (0, 1, 2)}
    for k in range(repeats):
        for n in (0, 1, 2):
            print(f"[load {k + 1}/{repeats}] beside {n} busy process(es): quadsitl run {scenario} --duration "
                  f"{duration:g} with {', '.join(WAITS)} ...", flush=True)
            with busy(n):
                for w, extra in WAITS.items():
                    out[n][w].append(project_rtf(scenario, duration, extra))
    return out


def print_load(runs: dict[int, dict[str, list[dict]]]) -> None:
    med = {n: {w: statistics.median(r["plant"]["rtf"] for r in rs) for w, rs in ws.items()} for n, ws in runs.items()}
    for n, ws in runs.items():
        for w, rs in ws.items():
            rtfs = [r["plant"]["rtf"] for r in rs]
            missed = sum(r["fc"]["missed_samples"] + r["plant"]["missed_commands"] for r in rs)
            r = rs[len(rs) // 2]
            spins = "; ".join(f"{who} {r[who]['spin_hits']}/{r[who]['spin_misses']}/{r[who]['spin_blocked']}"
                              for who in ("plant", "fc"))
            paired = statistics.median(r["plant"]["rtf"] / b["plant"]["rtf"] for r, b in zip(rs, ws["block"]))
            print(f"beside {n} busy, {w:13s} {med[n][w]:7.1f} x  ({min(rtfs):.1f}-{max(rtfs):.1f}); ratio to "
                  f"blocking {med[n][w] / med[n]['block']:.2f} (median of the rounds' own ratios {paired:.2f}); "
                  f"missed samples {missed}; spins hit/miss/blocked {spins}")
    gain_auto = med[0]["auto"] / med[0]["block"]
    gain_fixed = med[0]["fixed 2000 us"] / med[0]["block"]
    one = med[1]["auto"] / med[1]["block"]
    print(f"goal: beside 1 busy process auto >= 0.9 x blocking: {one:.2f} {'met' if one >= 0.9 else 'not met'}; "
          f"idle polling gain auto {gain_auto:.2f} >= 0.95 x the fixed spin's {gain_fixed:.2f}: "
          f"{gain_auto / gain_fixed:.2f} {'met' if gain_auto >= 0.95 * gain_fixed else 'not met'}; "
          f"beside 2 busy processes every run finished")


def project_rtf(scenario: str, duration: float, extra: list[str] = ()) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        fc_stats, plant_stats = Path(tmp) / "fc.json", Path(tmp) / "plant.json"
        cmd = [sys.executable, "-m", "gcs_tools.cli", "run", scenario, "--duration", str(duration),
               "--log", str(Path(tmp) / "b.tlog"), "--fc-stats", str(fc_stats), "--plant-stats", str(plant_stats),
               "--progress-s", "1000", *extra]
        res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if res.returncode != 0:
            raise SystemExit(res.stderr)
        return {"fc": json.loads(fc_stats.read_text()), "plant": json.loads(plant_stats.read_text()),
                "spin_us": json.loads(plant_stats.read_text()).get("spin_us", 0.0)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="default", help="scenario (default: the defaults, MIAC on)")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per project run")
    ap.add_argument("--position-scenario", default="flight",
                    help="scenario flown under position control, reported beside --scenario (default: flight)")
    ap.add_argument("--round-trips", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=3,
                    help="interleaved repeats of every measurement; medians are reported (min-max beside)")
    ap.add_argument("--load-duration", type=float, default=20.0,
                    help="simulated seconds per run beside the CPU-bound processes (0: skip that part)")
    ap.add_argument("--load-repeats", type=int, default=2,
                    help="interleaved rounds beside 0, 1, 2 busy processes (0: skip the waiting beside other work)")
    ap.add_argument("--only-load", action="store_true", help="measure only the waiting beside other work")
    a = ap.parse_args()
    if a.load_repeats < 0:
        ap.error("--load-repeats must be >= 0")
    if a.only_load and (a.load_repeats == 0 or a.load_duration <= 0):
        ap.error("--only-load needs --load-repeats >= 1 and --load-duration > 0")
    if a.only_load:
        print_load(beside_load(a.scenario, a.load_duration, a.load_repeats))
        return
    print(f"machine: {os.cpu_count()} cores, python {sys.version.split()[0]}", flush=True)
    runs: dict[str, list] = {k: [] for k in ("project", "block", "fixed", "position", "mavlink", "raw", "raw-poll")}
    for k in range(a.repeats):
        print(f"[{k + 1}/{a.repeats}] quadsitl run {a.scenario} --duration {a.duration} (lockstep, defaults); "
              "again with --spin-us 0 and 2000; ping-pongs: pymavlink, socket, socket polling ...", flush=True)
        runs["project"].append(project_rtf(a.scenario, a.duration))
        runs["block"].append(project_rtf(a.scenario, a.duration, ["--spin-us", "0"])["plant"]["rtf"])
        runs["fixed"].append(project_rtf(a.scenario, a.duration, ["--spin-us", "2000"])["plant"]["rtf"])
        runs["position"].append(project_rtf(a.position_scenario, a.duration))
        for mode in ("mavlink", "raw", "raw-poll"):
            runs[mode].append(ping_pong(mode, a.round_trips))
    order = sorted(range(a.repeats), key=lambda i: runs["project"][i]["plant"]["rtf"])
    r = runs["project"][order[len(order) // 2]]           # the median run, with its own breakdown
    rtf = r["plant"]["rtf"]
    rtfs = [x["plant"]["rtf"] for x in runs["project"]]
    med = {k: statistics.median(v) for k, v in runs.items() if k not in ("project", "position")}
    pos_order = sorted(range(a.repeats), key=lambda i: runs["position"][i]["plant"]["rtf"])
    pos = runs["position"][pos_order[len(pos_order) // 2]]
    pos_rtfs = [x["plant"]["rtf"] for x in runs["position"]]
    rtf_block, mav_rt, raw_rt, poll_rt = med["block"], med["mavlink"], med["raw"], med["raw-poll"]
    load = (beside_load(a.scenario, a.load_duration, a.load_repeats)
            if a.load_duration > 0 and a.load_repeats > 0 else None)
    print("MAVLink encode/decode cost ...", flush=True)
    generic_us, mav_us = mavlink_cost_us()
    it_us = 1e6 * PERIOD_S / rtf
    print()
    print(f"project lockstep RTF            {rtf:8.1f} x   median of {a.repeats} ({min(rtfs):.1f}-{max(rtfs):.1f}); "
          f"{it_us:.0f} us per iteration, both processes; spin {r['spin_us']}")
    print(f"  same, processes block at once {rtf_block:8.1f} x   (ratio {rtf / rtf_block:.2f}; "
          f"{min(runs['block']):.1f}-{max(runs['block']):.1f})")
    print(f"  same, fixed 2 ms spin         {med['fixed']:8.1f} x   (its gain over blocking {med['fixed'] / rtf_block:.2f}; "
          f"the default's gain / it {rtf / med['fixed']:.2f})")
    print(f"  firmware compute / iteration  {r['fc']['compute_us_mean']:8.1f} us mean, "
          f"{r['fc']['compute_us_p99']:.1f} us p99")
    print(f"  plant physics / iteration     {r['plant']['physics_us_per_sample']:8.1f} us")
    print(f"position control on ({a.position_scenario}) {pos['plant']['rtf']:6.1f} x   median ({min(pos_rtfs):.1f}-"
          f"{max(pos_rtfs):.1f}); firmware compute {pos['fc']['compute_us_mean']:.1f} us mean; "
          f"ratio to attitude only {pos['plant']['rtf'] / rtf:.2f}; goal >= 40 x "
          f"{'met' if pos['plant']['rtf'] >= 40 else 'not yet'}")
    print(f"  turnaround (critical path)    firmware {r['fc']['turnaround_us_mean']:.1f} us (sample read -> answer "
          f"sent), plant {r['plant']['turnaround_us_mean']:.1f} us (command decoded -> next sample sent); "
          f"the rest of {it_us:.0f} us is the two loopback hand-offs and the reads")
    print(f"  MAVLink pack+parse / iter.    {mav_us:8.1f} us  ({100 * mav_us / it_us:.0f} % of an iteration; "
          f"pymavlink's generic path {generic_us:.1f} us, ratio {mav_us / generic_us:.2f})")
    for name, rt in (("bare pymavlink ping-pong", mav_rt), ("bare socket ping-pong", raw_rt),
                     ("bare socket ping-pong, polling", poll_rt)):
        print(f"{name:31s} {rt:8.0f} round trips/s = {rt * PERIOD_S:6.1f} x at 100 Hz (median); "
              f"ratio project / it {rtf / (rt * PERIOD_S):.2f}")
    print(f"goal: >= 40 x real time  {'met' if rtf >= 40 else 'not yet'}; normalised to a reference machine "
          f"(pymavlink ping-pong 55 x): {55 * rtf / (mav_rt * PERIOD_S):.1f} x")
    if load is not None:
        print_load(load)

if __name__ == "__main__":
    main()
