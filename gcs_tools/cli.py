"""``quadsitl``: the command-line entry point (plant, fc, run, ...)."""
from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    from fc_firmware import main as fc_main
    from sitl_plant import main as plant_main

    from gcs_tools import bridge as bridge_mod
    from gcs_tools import check as check_mod
    from gcs_tools import client
    from gcs_tools import logexport
    from gcs_tools import mission_cli
    from gcs_tools import plot as plot_mod
    from gcs_tools import run as run_mod
    from gcs_tools import sweep as sweep_mod
    from gcs_tools import sweep_plot
    from gcs_tools import up as up_mod

    ap = argparse.ArgumentParser(prog="quadsitl", description="Software-in-the-loop quadrotor with adaptive attitude control.")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("plant", help="run the physics process alone (HIL TCP server)", description=plant_main.__doc__)
    plant_main.add_arguments(p)
    p.set_defaults(func=plant_main.run)
    p = sub.add_parser("fc", help="run the flight-controller process alone (HIL TCP client)", description=fc_main.__doc__)
    fc_main.add_arguments(p)
    p.set_defaults(func=fc_main.run)
    p = sub.add_parser("run", help="fly a scenario: plant + firmware as separate processes", description=run_mod.__doc__)
    run_mod.add_arguments(p)
    p.set_defaults(func=run_mod.main)
    p = sub.add_parser("check", help="fly scenarios in parallel and judge their [[expect]] tables (CI reports)",
                       description=check_mod.__doc__)
    check_mod.add_arguments(p)
    p.set_defaults(func=check_mod.main)
    p = sub.add_parser("up", help="long-running headless SITL vehicles for ground stations", description=up_mod.__doc__)
    up_mod.add_arguments(p)
    p.set_defaults(func=up_mod.main)
    p = sub.add_parser("bridge", help="publish vehicles' telemetry on zenoh (and forward setpoints back)",
                       description=bridge_mod.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    bridge_mod.add_arguments(p)
    p.set_defaults(func=bridge_mod.main)
    p = sub.add_parser("sweep", help="fly a campaign (parameter sweep, Monte-Carlo) on a Dask cluster",
                       description=sweep_mod.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sweep_mod.add_arguments(p)
    p.set_defaults(func=sweep_mod.main)
    p = sub.add_parser("sweep-plot", help="draw a campaign's results (metric vs axis, heat maps, success rates) to PNG",
                       description=sweep_plot.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sweep_plot.add_arguments(p)
    p.set_defaults(func=sweep_plot.main)
    p = sub.add_parser("plot", help="draw the paper's figures (4, 5, 7, 9), a track or the estimate from firmware logs to PNG",
                       description=plot_mod.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    plot_mod.add_arguments(p)
    p.set_defaults(func=plot_mod.main)
    p = sub.add_parser("log", help="export firmware logs as CSV, Parquet or ULog (log export LOG --format F)",
                       description=logexport.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    logexport.add_arguments(p)
    client.add_subcommands(sub)
    mission_cli.add_subcommands(sub)
    args = ap.parse_args(argv)
    if args.command == "watch" and args.zenoh:
        return bridge_mod.watch_zenoh(args)
    if args.func.__module__ == client.__name__:
        return client.run_client(args.func, args)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
