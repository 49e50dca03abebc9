"""The ``quadsitl`` entry point: every command is reachable, and only the chosen command's module is
imported (start-up is on every command's critical path, ``check``'s before its first flight)."""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import pytest

from gcs_tools import cli


def _choices(ap: argparse.ArgumentParser) -> set[str]:
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    return set(sub.choices)


def test_the_full_parser_has_every_command_and_the_tables_name_what_the_modules_register():
    names = _choices(cli.build_parser())
    assert names == set(cli.COMMANDS) | {n for group in cli.GROUPS.values() for n in group}
    for module, group in cli.GROUPS.items():      # a group's module registers exactly the names listed
        for name in group:
            assert _choices(cli.build_parser(name)) == set(group), (module, name)


@pytest.mark.parametrize("name", sorted(cli.COMMANDS))
def test_each_command_alone_is_registered_and_parses_its_help(name, capsys):
    ap = cli.build_parser(name)
    assert _choices(ap) == {name}
    with pytest.raises(SystemExit) as stop:
        ap.parse_args([name, "--help"])
    assert stop.value.code == 0
    assert f"usage: quadsitl {name}" in capsys.readouterr().out


def _modules_after(argv: list[str]) -> set[str]:
    code = ("import sys, json\nfrom gcs_tools import cli\n"
            "try:\n    cli.main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
            "sys.stderr.write(json.dumps(sorted(sys.modules)))")
    res = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=60)
    return set(json.loads(res.stderr.splitlines()[-1]))


def test_check_imports_neither_plotting_nor_zenoh_nor_dask_nor_scipy():
    loaded = _modules_after(["check", "--help"])
    assert "gcs_tools.check" in loaded
    for heavy in ("matplotlib", "zenoh", "dask", "distributed", "scipy", "gcs_tools.plot", "gcs_tools.sweep",
                  "gcs_tools.bridge", "fc_firmware.main"):
        assert heavy not in loaded, heavy


def test_an_unknown_command_lists_them_all():
    res = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "fly-me"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert "invalid choice: 'fly-me'" in res.stderr
    for name in ("check", "params", "mission", "sweep-plot"):
        assert name in res.stderr


def test_the_fork_server_starts_early_for_check_but_not_for_its_help_or_the_two_process_path(monkeypatch):
    from gcs_tools import forkserver
    started: list[bool] = []
    monkeypatch.setattr(forkserver, "start", lambda: started.append(True))
    for argv in (["--help"], ["-h", "x"], ["--processes", "fig4"]):
        forkserver.start_for_check(argv)
        assert not started, argv
    forkserver.start_for_check(["fig4", "--jobs", "2"])
    assert started == [True]


def test_commands_and_their_children_run_blas_on_one_thread_unless_told_otherwise():
    """What a command's child process finds in its environment, with and without a value given."""
    probe = ("import subprocess, sys\nfrom gcs_tools import cli\n"
             "try:\n    cli.main(['check', '--help'])\nexcept SystemExit:\n    pass\n"
             "child = 'import os; print(os.environ[\"OPENBLAS_NUM_THREADS\"], os.environ[\"OMP_NUM_THREADS\"])'\n"
             "print(subprocess.run([sys.executable, '-c', child], capture_output=True, text=True).stdout)")
    for given, expect in ((None, "1 1"), ("3", "3 1")):
        env = {k: v for k, v in os.environ.items() if k not in cli.ONE_BLAS_THREAD}
        if given:
            env["OPENBLAS_NUM_THREADS"] = given
        res = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=60)
        assert res.stdout.strip().splitlines()[-1] == expect, res.stderr
