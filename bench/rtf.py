"""Lockstep real-time factor of the two-process SITL, with baselines measured in the same run.

    python bench/rtf.py [--duration 60] [--round-trips 5000] [--repeats 3]

Prints:
  * the project's lockstep RTF at the defaults (the default scenario: 100 Hz, MIAC on, square
    waves, load change; simulated s per wall s), per-iteration firmware compute time and plant
    physics time, and the MAVLink share of an iteration (encode + decode of the three plant-link
    messages, measured in-process, with pymavlink's generic path and with the project's);
  * a bare pymavlink ping-pong between two processes over loopback TCP with the same three
    messages (HIL_SENSOR + HIL_STATE_QUATERNION one way, HIL_ACTUATOR_CONTROLS back);
  * a bare-socket ping-pong of the same byte counts, blocking and polling (the project polls for
    its lockstep peer when each process has a core: `quadsitl run --spin-us`);
  * the project again with --spin-us 0;
  * the project on a flight with position control on (the shipped ``flight`` scenario: take-off,
    goto legs under the position loops, MIAC inside), beside the attitude-only figure;
and the ratios, so the figure holds on a noisy machine.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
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
    a = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores, python {sys.version.split()[0]}", flush=True)
    runs: dict[str, list] = {k: [] for k in ("project", "block", "position", "mavlink", "raw", "raw-poll")}
    for k in range(a.repeats):
        print(f"[{k + 1}/{a.repeats}] quadsitl run {a.scenario} --duration {a.duration} (lockstep, defaults); "
              "again with --spin-us 0; ping-pongs: pymavlink, socket, socket polling ...", flush=True)
        runs["project"].append(project_rtf(a.scenario, a.duration))
        runs["block"].append(project_rtf(a.scenario, a.duration, ["--spin-us", "0"])["plant"]["rtf"])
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
    print("MAVLink encode/decode cost ...", flush=True)
    generic_us, mav_us = mavlink_cost_us()
    it_us = 1e6 * PERIOD_S / rtf
    print()
    print(f"project lockstep RTF            {rtf:8.1f} x   median of {a.repeats} ({min(rtfs):.1f}-{max(rtfs):.1f}); "
          f"{it_us:.0f} us per iteration, both processes; spin {r['spin_us']:g} us")
    print(f"  same, processes block at once {rtf_block:8.1f} x   (ratio {rtf / rtf_block:.2f}; "
          f"{min(runs['block']):.1f}-{max(runs['block']):.1f})")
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

if __name__ == "__main__":
    main()
