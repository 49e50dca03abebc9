"""``quadsitl fc``: the flight-controller process (its command line; the loop is
:class:`fc_firmware.vehicle.firmware_process.FirmwareProcess`).

It connects to the plant (TCP client, PX4 convention), runs exactly one loop
iteration per plant sample, answers with HIL_ACTUATOR_CONTROLS and writes the
onboard log. Time comes only from the samples (integer us).
"""
from __future__ import annotations

import argparse
import sys


from fc_firmware.parameters.config import ConfigError, check_allocation, load_firmware_table
from fc_firmware.vehicle.firmware_process import FirmwareProcess, log
from fc_firmware.vehicle.autopilot import Autopilot
from fc_firmware.parameters.param_table import make_param_table
from fc_firmware.mavlink import signing
from fc_firmware.navigator.mission import plan as mission_plan
from fc_firmware.parameters.params import ParamError
from simlink import sched
from simlink.process import Terminate, stop_on_sigterm, stopping
from simlink.spin import parse_spin_us

BASE_PLANT_PORT = 4560
GCS_PORT, GCS_REMOTE_PORT = 18570, 14550       # PX4 SITL: GCS link
API_PORT, API_REMOTE_PORT = 14580, 14540       # PX4 SITL: offboard API link


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--scenario", help="scenario/config TOML: its [firmware.params] are applied")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="set a parameter (repeatable)")
    ap.add_argument("--instance", type=int, default=0, help="instance i: plant port 4560+i, system id 1+i")
    ap.add_argument("--plant", help="plant address HOST:PORT (default 127.0.0.1:4560+instance)")
    ap.add_argument("--log", help="write the onboard flight log (.tlog) here")
    ap.add_argument("--log-max-mb", type=float, default=0.0,
                    help="stop the log's per-iteration records once it is this large (0: no limit; about 234 MB/h)")
    ap.add_argument("--realtime", dest="lockstep", action="store_false", help="the plant runs in real time")
    ap.add_argument("--once", action="store_true", help="exit when the plant closes the link (end of a run)")
    ap.add_argument("--sample-timeout-s", type=float, default=0.1, help="report/failsafe after this long without samples")
    ap.add_argument("--connect-timeout-s", type=float, default=30.0, help="wait this long for the plant")
    ap.add_argument("--progress-s", type=float, default=1.0, help="print a status line every this many simulated s")
    ap.add_argument("--name-vehicle", action="store_true",
                    help="begin each status line with 'vehicle N: ' and name the vehicle in the closing statistics "
                         "line (N: the system id), as a fleet's vehicles do")
    ap.add_argument("--stats", help="write loop statistics (JSON) here at the end")
    ap.add_argument("--spin-us", type=parse_spin_us, default=None, metavar="auto|US",
                    help="lockstep: poll the links before blocking: auto (default) only while polling pays, "
                         "US a fixed budget, 0 block at once")
    sched.add_process_argument(ap)
    ap.add_argument("--no-gcs", dest="gcs", action="store_false", help="no ground-station links")
    ap.add_argument("--bind", default="127.0.0.1", help="address the GCS links bind to (default loopback only)")
    ap.add_argument("--gcs-port", type=int, help=f"GCS link port (default {GCS_PORT}+instance; 0: free port)")
    ap.add_argument("--gcs-remote", help=f"GCS address (default 127.0.0.1:{GCS_REMOTE_PORT}+instance)")
    ap.add_argument("--api-port", type=int, help=f"offboard API link port (default {API_PORT}+instance)")
    ap.add_argument("--api-remote", help=f"offboard API address (default 127.0.0.1:{API_REMOTE_PORT}+instance)")
    ap.add_argument("--signing-key", metavar="FILE",
                    help="MAVLink 2 signing key file (64 hex digits or a passphrase): state-changing messages must be signed")


def build_controller(args: argparse.Namespace) -> tuple[Autopilot, list]:
    table = make_param_table()
    schedule = load_firmware_table(table, args.scenario) if args.scenario else []
    for item in args.param:
        name, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"--param {item!r}: expected NAME=VALUE")
        try:
            table.set(name.strip().upper(), float(value))
        except ValueError as exc:
            raise ConfigError(f"--param {item!r}: {exc}") from None
    if args.param:
        check_allocation(table, "--param:")
    ap = Autopilot(table)
    plan = mission_plan.load_file(args.scenario, table) if args.scenario else None
    if plan is not None:
        ap.load_plan(plan)
    return ap, schedule


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="quadsitl fc", description=__doc__)
    add_arguments(ap)
    return run(ap.parse_args(argv))


MAX_INSTANCE = 254            # MAVLink system ids are 1..255: instance i is system 1 + i


def instance_refusal(i: int) -> str | None:
    """Why ``i`` is no instance (None: it is one)."""
    return None if 0 <= i <= MAX_INSTANCE else f"instance {i}: must be 0..{MAX_INSTANCE} (MAVLink system id 1 + instance)"


def instance_defaults(args: argparse.Namespace) -> None:
    """The plant address and the GCS ports not given, from the instance (PX4's SITL layout); a
    ConfigError for an instance out of range."""
    i = args.instance
    why = instance_refusal(i)
    if why:
        raise ConfigError(f"--{why}")
    if args.plant is None:
        args.plant = f"127.0.0.1:{BASE_PLANT_PORT + i}"
    args.gcs_port = GCS_PORT + i if args.gcs_port is None else args.gcs_port
    args.api_port = API_PORT + i if args.api_port is None else args.api_port
    args.gcs_remote = args.gcs_remote or f"127.0.0.1:{GCS_REMOTE_PORT + i}"
    args.api_remote = args.api_remote or f"127.0.0.1:{API_REMOTE_PORT + i}"


def run(args: argparse.Namespace) -> int:
    try:
        instance_defaults(args)
    except ConfigError as exc:
        log(f"error: {exc}")
        return 2
    try:
        fc, schedule = build_controller(args)
    except (ConfigError, ParamError) as exc:
        log(f"error: {exc}")
        return 2
    stop_on_sigterm()
    try:
        proc = FirmwareProcess(args, fc, schedule)
    except signing.SigningError as exc:
        log(f"error: {exc}")
        return 2
    except OSError as exc:
        log(f"error: cannot open the GCS links: {exc}")
        return 3
    try:
        return proc.run()
    except Terminate as exc:
        log(f"stopped by {exc}")
        return 0
    except KeyboardInterrupt:
        log("interrupted")
        return 130
    except ConnectionError as exc:
        log(f"error: {exc}")
        return 3
    finally:
        stopping()            # a SIGTERM from now on must not cut close() and its summary short
        proc.close()


if __name__ == "__main__":
    sys.exit(main())
