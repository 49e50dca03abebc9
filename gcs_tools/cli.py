"""``quadsitl``: the command-line entry point (plant, fc, run, check, ...).

Only the module of the command given is imported (``quadsitl check`` does not load the plotting,
zenoh or Dask code, nor they the firmware): start-up is part of every command's time, and of
``check``'s critical path before its first flight. ``quadsitl --help`` and an unknown command
import them all, to list them.

Every command, and every process it starts, runs its BLAS (numpy's OpenBLAS) on one thread: the
linear algebra here is on matrices of a few rows, where more threads only spin, and the
parallelism is in flights, jobs and workers. Two flights side by side lost up to 60 % of their
start-up to each other's BLAS threads (``quadsitl check --jobs 2``, the ``*_est`` scenarios). A
value already in the environment wins.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import Callable, NamedTuple

#: set before numpy is imported (here, and in every child process through the environment)
ONE_BLAS_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def one_blas_thread() -> None:
    """:data:`ONE_BLAS_THREAD` in the environment, unless set already: call it before numpy is
    imported (it then holds here, and in every child process through the environment)."""
    for name, value in ONE_BLAS_THREAD.items():
        os.environ.setdefault(name, value)


class Command(NamedTuple):
    """One sub-command: the module that implements it and how it is registered."""

    module: str
    help: str
    func: str = "main"          # the module's entry point, called with the parsed arguments
    raw: bool = False           # keep the module docstring's line breaks in --help
    early: str = ""             # "module:function" called with the command's arguments before the
                                # module is imported: slow work that can overlap its imports


#: the sub-commands whose module adds one parser (its ``add_arguments``), in the order of --help
COMMANDS: dict[str, Command] = {
    "plant": Command("sitl_plant.main", "run the physics process alone (HIL TCP server)", func="run"),
    "fc": Command("fc_firmware.main", "run the flight-controller process alone (HIL TCP client)", func="run"),
    "run": Command("gcs_tools.run", "fly a scenario: plant + firmware as separate processes"),
    "check": Command("gcs_tools.check", "fly scenarios in parallel and judge their [[expect]] tables (CI reports)",
                     early="gcs_tools.forkserver:start_for_check"),
    "up": Command("gcs_tools.up", "long-running headless SITL vehicles for ground stations"),
    "bridge": Command("gcs_tools.bridge", "publish vehicles' telemetry on zenoh (and forward setpoints back)",
                      raw=True),
    "sweep": Command("gcs_tools.sweep", "fly a campaign (parameter sweep, Monte-Carlo) on a Dask cluster", raw=True),
    "sweep-plot": Command("gcs_tools.sweep_plot",
                          "draw a campaign's results (metric vs axis, heat maps, success rates) to PNG", raw=True),
    "plot": Command("gcs_tools.plot",
                    "draw the paper's figures (4, 5, 7, 9), a track or the estimate from firmware logs to PNG", raw=True),
    "margins": Command("gcs_tools.margins", "stability margins of the tilt, height and position loops per airframe "
                       "and loop rate (docs/control.md)", raw=True),
    "log": Command("gcs_tools.logexport", "export firmware logs as CSV, Parquet or ULog (log export LOG --format F)",
                   func="", raw=True),
}
#: modules that register several sub-commands themselves (``add_subcommands``), by the names they add
GROUPS: dict[str, tuple[str, ...]] = {
    "gcs_tools.client": ("params", "setpoint", "watch", "excite", "apply-inertia", "arm", "disarm"),
    "gcs_tools.mission_cli": ("mission",),
}


def _register(sub: argparse._SubParsersAction, name: str) -> None:
    c = COMMANDS[name]
    mod = importlib.import_module(c.module)
    p = sub.add_parser(name, help=c.help, description=mod.__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter if c.raw else argparse.HelpFormatter)
    mod.add_arguments(p)
    if c.func:
        p.set_defaults(func=getattr(mod, c.func))


def _start_early(c: Command, argv: list[str]) -> None:
    if c.early:
        module, func = c.early.split(":")
        getattr(importlib.import_module(module), func)(argv)


def _group_of(name: str) -> str | None:
    return next((m for m, names in GROUPS.items() if name in names), None)


def build_parser(command: str | None = None, argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser for ``command`` alone (its module only imported; its ``early`` work started with
    ``argv``, the command's arguments, unless None), or for all of them."""
    ap = argparse.ArgumentParser(prog="quadsitl", description="Software-in-the-loop quadrotor with adaptive attitude control.")
    sub = ap.add_subparsers(dest="command", required=True)
    group = _group_of(command) if command else None
    if command in COMMANDS:
        if argv is not None:
            _start_early(COMMANDS[command], argv)
        _register(sub, command)
    elif group:
        importlib.import_module(group).add_subcommands(sub)
    else:
        for name in COMMANDS:
            _register(sub, name)
        for module in GROUPS:
            importlib.import_module(module).add_subcommands(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    one_blas_thread()
    command = argv[0] if argv and not argv[0].startswith("-") else None
    args = build_parser(command, argv[1:]).parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    if args.command == "watch" and args.zenoh:
        from gcs_tools import bridge
        return bridge.watch_zenoh(args)
    if func.__module__ == "gcs_tools.client":
        from gcs_tools import client
        return client.run_client(func, args)
    return func(args)


if __name__ == "__main__":
    sys.exit(main())
