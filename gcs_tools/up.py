"""``quadsitl up``: long-running headless SITL vehicles (plant + firmware each) for ground stations.

Instance i: plant on TCP 127.0.0.1:4560+i, firmware with system id 1+i, GCS link UDP
18570+i -> 14550+i, offboard link 14580+i -> 14540+i (PX4's SITL layout). Lockstep paced to
--speed x real time by default (as Gazebo paces PX4), or --realtime. A vehicle that dies is
reported and the others keep flying; Ctrl-C or SIGTERM stops all. ``--inprocess``: the vehicles in
process, in real time, on the same ports (gcs_tools.inprocess_fleet).
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

from simlink.process import Terminate, logger, stop_on_sigterm, stopping
from simlink import sched
from fc_firmware.parameters.config import ConfigError
from sitl_plant import scenario as scenario_mod

from gcs_tools.ports import add_port_arguments, port_argv
from gcs_tools.run import VehicleArgv, boot, resolve_scenario, validate


say = logger("quadsitl up")          # one write per line (children share this stderr)


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--instances", type=int, default=1, help="number of vehicles (default 1)")
    ap.add_argument("--scenario", action="append", default=None,
                    help="scenario (default: hover); repeat to give vehicle k the k-th one")
    ap.add_argument("--realtime", action="store_true", help="free-running real time instead of paced lockstep")
    ap.add_argument("--inprocess", action="store_true",
                    help="every vehicle in process, in real time (a process per 8 vehicles, at most one per core; "
                         "docs/running.md): a fleet at a fraction of the CPU")
    ap.add_argument("--speed", type=float, default=1.0, help="lockstep pacing, x real time (0: as fast as possible)")
    sched.add_argument(ap)
    ap.add_argument("--log-dir", default="logs", help="firmware logs go to LOG_DIR/vehicle<sysid>.tlog")
    ap.add_argument("--instance-base", type=int, default=0, help="first instance number (port offset)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="firmware parameter override")
    add_port_arguments(ap)
    ap.add_argument("--plant-port", type=int, help="plant port of instance 0 (default 4560; +i)")
    ap.add_argument("--duration", type=float, default=1e9, help="simulated seconds (default: until stopped)")
    ap.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key file for every vehicle (see quadsitl fc)")


def _offset(base: int | None, default: int, k: int) -> int:
    """Vehicle k's port: the given first port (or the default) + k."""
    return (default if base is None else base) + k


def vehicle_argv(a: argparse.Namespace, path: Path, k: int) -> VehicleArgv:
    """Vehicle k (instance --instance-base + k): its plant's and its firmware's arguments."""
    i = a.instance_base + k
    plant_argv = [str(path), "--port", str(_offset(a.plant_port, 4560 + a.instance_base, k)),
                  "--duration", str(a.duration)]
    plant_argv += ["--realtime"] if a.realtime else ["--speed", str(a.speed)]
    fifo = sched.fifo_wanted(a.sched, a.realtime or a.speed > 0, a.instances)
    if fifo:
        plant_argv.append("--sched-fifo")
    named = ["--name-vehicle"] if a.instances > 1 else []     # a fleet's closing lines say whose they are
    plant_argv += ["--instance", str(i), *named]

    def firmware(address: str) -> list[str]:
        fc_argv = ["--plant", address, "--scenario", str(path), "--instance", str(i),
                   "--log", str(Path(a.log_dir) / f"vehicle{1 + i}.tlog"), "--progress-s", "1e9", *port_argv(a, k),
                   *named]
        if a.realtime:
            fc_argv.append("--realtime")
        if fifo:
            fc_argv.append("--sched-fifo")
        if a.signing_key:
            fc_argv += ["--signing-key", a.signing_key]
        for item in a.param:
            fc_argv += ["--param", item]
        return fc_argv
    return VehicleArgv(f"vehicle {1 + i}'s ", plant_argv, firmware)


def vehicle_line(a: argparse.Namespace, k: int, extra: str = "") -> str:
    """Vehicle k's line on stdout once it flies: where a ground station and an offboard API find it."""
    gcs = _offset(a.gcs_remote_port, 14550 + a.instance_base, k)
    api = _offset(a.api_remote_port, 14540 + a.instance_base, k)
    return (f"vehicle {1 + a.instance_base + k}: GCS udpin:127.0.0.1:{gcs} (MAVProxy --master=udp:127.0.0.1:{gcs}, "
            f"QGC UDP {gcs}); offboard udp://127.0.0.1:{api} (MAVSDK){extra}")


def up_inprocess(a: argparse.Namespace, paths: list[Path]) -> int:
    """``quadsitl up --inprocess``: the vehicles in process, in real time (gcs_tools.inprocess_fleet),
    until stopped or --duration. Lockstep at 1x is the same flight paced the same way (every step has
    its answer), so the default --speed 1 is taken as real time; another speed is refused."""
    from gcs_tools import engine, inprocess_fleet

    refused = [why for asked, why in ((not a.realtime and a.speed != 1.0, f"--speed {a.speed:g} (it flies in real time)"),
                                      (a.plant_port is not None, "--plant-port (there is no plant link)"),
                                      (a.sched == "fifo", "--sched fifo")) if asked]
    if refused:
        say(f"error: --inprocess cannot take {'; '.join(refused)}")
        return 2
    signing = ["--signing-key", a.signing_key] if a.signing_key else []
    vehicles = [inprocess_fleet.FleetVehicle(paths[k if len(paths) > 1 else 0],
                                             str(Path(a.log_dir) / f"vehicle{1 + a.instance_base + k}.tlog"),
                                             a.instance_base + k, [*port_argv(a, k), *signing], tuple(a.param), None,
                                             1e9, a.duration, named=a.instances > 1) for k in range(a.instances)]
    why = inprocess_fleet.refusal(vehicles)
    if why:
        say(f"error: {why}")
        return 2

    def started() -> None:
        for k in range(a.instances):
            print(vehicle_line(a, k, "; in process"), flush=True)
        say(f"{a.instances} vehicle(s) up (in process, real time); Ctrl-C stops")

    stop_on_sigterm()
    try:
        inprocess_fleet.fly(vehicles, started=started)
        return 0
    except engine.FlightFailed as exc:
        say(f"error: {exc}")
        return 1
    except (Terminate, KeyboardInterrupt):
        say("stopping")
        return 0
    finally:
        stopping()


def main(a: argparse.Namespace) -> int:
    names = a.scenario or ["hover"]
    if len(names) not in (1, a.instances):
        say(f"error: {len(names)} scenarios for {a.instances} vehicles: give one, or one per vehicle")
        return 2
    try:
        paths = [resolve_scenario(n) for n in names]
        for path in paths:
            validate(path, a.param)
    except (scenario_mod.ScenarioError, ConfigError) as exc:
        say(f"error: {exc}")
        return 2
    Path(a.log_dir).mkdir(parents=True, exist_ok=True)
    if a.inprocess:
        return up_inprocess(a, paths)
    children: list[subprocess.Popen] = []
    vehicles: dict[int, list[subprocess.Popen]] = {}

    def spawn(name: str, module: str, argv: list[str], **kw) -> subprocess.Popen:
        children.append(subprocess.Popen([sys.executable, "-u", "-m", module, *argv], **kw))
        return children[-1]

    stop_on_sigterm()     # the first SIGTERM / Ctrl-C stops everything; later ones cannot cut the cleanup short
    try:
        specs = [vehicle_argv(a, paths[k if len(paths) > 1 else 0], k) for k in range(a.instances)]
        for k, b in enumerate(boot(specs, spawn, None)):
            vehicles[1 + a.instance_base + k] = [b.plant, b.fc]
            print(vehicle_line(a, k, f"; plant tcp {b.address}"), flush=True)
        say(f"{len(vehicles)} vehicle(s) up ({'real time' if a.realtime else f'lockstep at {a.speed:g}x'}); "
            "Ctrl-C stops")
        alive = set(vehicles)
        while alive:
            for sysid in sorted(alive):
                codes = [p.poll() for p in vehicles[sysid]]
                if any(c is not None for c in codes):
                    say(f"vehicle {sysid} stopped (plant exit {codes[0]}, firmware exit {codes[1]}); "
                        "the others keep flying")
                    for p in vehicles[sysid]:
                        if p.poll() is None:
                            p.terminate()
                    alive.discard(sysid)
            time.sleep(0.2)
        return 1
    except (Terminate, KeyboardInterrupt):
        say("stopping")
        return 0
    except RuntimeError as exc:
        say(f"error: {exc}")
        return 1
    finally:
        stopping()                # a second SIGTERM must not cut the cleanup short
        for p in children:
            if p.poll() is None:
                p.terminate()
        for p in children:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
