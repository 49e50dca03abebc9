"""Bad files, given to every command that reads one, as a user would: exit code 2, one line on
stderr naming the file and the reason, never a traceback; a damaged log keeps every good record
and says how many it lost."""
from __future__ import annotations

import random
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, run_sitl
from gcs_tools.logread import lost_records, read_log
from simlink import tables, textfile

DEEP = 100_000
BIG_BYTES = 50 * 1024 * 1024


def quadsitl(*args, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs_tools.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout)


def refused(res: subprocess.CompletedProcess, *reason: str) -> None:
    assert res.returncode == 2, (res.returncode, res.stderr[-2000:])
    assert "Traceback" not in res.stderr, res.stderr[-3000:]
    for part in reason:
        assert part in res.stderr, res.stderr[-2000:]


@pytest.fixture(scope="module")
def bad(tmp_path_factory) -> dict[str, Path]:
    """The bad inputs: deeply nested TOML and JSON, Latin-1, random bytes (seeded), 50 MB."""
    base = tmp_path_factory.mktemp("bad")
    files = {
        "deep.toml": ("a = " + "[" * DEEP).encode(),
        "deep_firmware.toml": ("[firmware]\nparams = " + "[" * DEEP).encode(),
        "deep.plan": ("[" * DEEP + "]" * DEEP).encode(),
        "latin1.toml": '[scenario]\nname = "café"\n'.encode("latin-1"),
        "latin1.plan": '{"fileType": "Plan", "groundStation": "café"}'.encode("latin-1"),
        "random.bin": random.Random(7).randbytes(20_000),
    }
    for name, data in files.items():
        (base / name).write_bytes(data)
    big = base / "big.toml"
    with open(big, "wb") as f:             # a valid TOML file (one long comment), only too big
        f.write(b"[scenario]\nduration_s = 1.0\n# ")
        f.truncate(BIG_BYTES)
    (base / "plan_deep.toml").write_text('[mission]\nplan = "deep.plan"\n')
    (base / "camp_deep.toml").write_text('[campaign]\nscenario = "fig4"\nx = ' + "[" * DEEP)
    (base / "camp_latin1.toml").write_text('[campaign]\nscenario = "latin1.toml"\n')
    return {p.name: p for p in base.iterdir()} | {"big.toml": big}


DEEP_REASON = f"nested more than {textfile.MAX_DEPTH} levels deep"
UTF8_REASON = "not UTF-8 text (byte 0xe9 at offset 22)"


@pytest.mark.parametrize("command,name,reason", [
    (("run",), "deep.toml", DEEP_REASON),
    (("run",), "deep_firmware.toml", DEEP_REASON),
    (("run",), "plan_deep.toml", DEEP_REASON),
    (("run",), "latin1.toml", UTF8_REASON),
    (("run",), "random.bin", "not UTF-8 text"),
    (("run",), "big.toml", "larger than a scenario file may be"),
    (("check",), "deep.toml", DEEP_REASON),
    (("check",), "big.toml", "larger than a scenario file may be"),
    (("plant",), "latin1.toml", UTF8_REASON),
    (("plant",), "deep.toml", DEEP_REASON),
    (("fc", "--scenario"), "deep_firmware.toml", DEEP_REASON),
    (("fc", "--scenario"), "big.toml", "larger than a configuration file may be"),
    (("fc", "--scenario"), "latin1.toml", UTF8_REASON),
    (("fc", "--scenario"), "plan_deep.toml", DEEP_REASON),
    (("up", "--scenario"), "deep.toml", DEEP_REASON),
    (("mission", "upload"), "deep.plan", DEEP_REASON),
    (("mission", "upload"), "latin1.plan", "not UTF-8 text (byte 0xe9"),
    (("mission", "upload"), "random.bin", "not UTF-8 text"),
    (("mission", "upload"), "big.toml", "larger than a mission file may be"),
    (("sweep",), "camp_deep.toml", DEEP_REASON),
    (("sweep",), "camp_latin1.toml", UTF8_REASON),
    (("log", "export", "--format", "ulog", "--scenario"), "deep.toml", DEEP_REASON),
])
def test_a_bad_file_is_refused_with_exit_2_and_its_reason(bad, command, name, reason):
    args = [*command, bad[name]]
    if command[0] == "log":
        args = ["log", "export", bad["random.bin"], *command[2:], bad[name]]
    res = quadsitl(*args)
    named = bad["deep.plan"] if name == "plan_deep.toml" else bad[name]       # the plan file the scenario names
    refused(res, reason, str(named))
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr     # one line, the reason


def test_a_50_mb_scenario_is_refused_unread(bad):
    res = quadsitl("run", bad["big.toml"])
    refused(res, f"{BIG_BYTES} bytes", f"({textfile.MAX_TOML_BYTES} bytes); refused unread")


@pytest.mark.parametrize("command", [("plot", "--figure", "4", "-o", "x.png"), ("log", "export", "--format", "csv")])
def test_random_bytes_are_not_a_quadsitl_log(bad, tmp_path, command):
    log = bad["random.bin"]
    args = [*command[:1], log, *command[1:]] if command[0] == "plot" else [*command[:2], log, *command[2:]]
    if "-o" in args:
        args[args.index("-o") + 1] = tmp_path / "x.png"
    else:
        args += ["-o", tmp_path / "x.csv"]
    res = quadsitl(*args)
    refused(res, f"{log}: not a quadsitl log, not MAVLink", "no firmware records")
    assert "old" not in res.stderr and "before flight phases" not in res.stderr
    assert not list(tmp_path.iterdir())                       # nothing written


@pytest.fixture(scope="module")
def damaged(tmp_path_factory):
    """A real 1 s flight's log, and a copy with bytes flipped in three places in its middle."""
    base = tmp_path_factory.mktemp("damaged")
    log = base / "fig4.tlog"
    res = run_sitl("fig4", log, "--duration", "1", "--no-expect")
    assert res.returncode == 0, res.stderr[-3000:]
    raw = bytearray(log.read_bytes())
    third = len(raw) // 3
    spots = [(third, third + 1500), (third + 5000, third + 5001), (2 * third, 2 * third + 700)]
    for lo, hi in spots:
        for k in range(lo, hi, 61):
            raw[k] ^= 0xA5
    bad = base / "damaged.tlog"
    bad.write_bytes(bytes(raw))
    return log, bad, spots


def test_a_damaged_log_keeps_every_good_record_and_counts_the_lost_ones(damaged):
    log, bad, spots = damaged
    good, got = read_log(str(log)), read_log(str(bad))
    lost = good.frames - got.frames                            # the frames whose CRC no longer holds
    assert lost > 0 and got.damage.records_lost == lost
    assert got.damage.places == len(spots)
    assert good.damage == (0, 0, 0, 0)
    # before and after the damage: the same iterations, the same values, each column at its own time
    keep = np.isin(good.time_us, got.time_us)
    assert got.time_us[0] == good.time_us[0] and got.time_us[-1] == good.time_us[-1]
    assert keep.sum() == len(got.time_us) >= len(good.time_us) - lost
    for name, column in good.columns.items():
        mine = got.columns[name]
        same = (mine == column[keep]) | np.isnan(mine)
        assert same.all(), name
        assert (np.isnan(mine) & ~np.isnan(column[keep])).sum() <= got.damage.rows_incomplete
    # the damage is in the middle: the first and last tenth of the flight are whole
    tenth = len(good.time_us) // 10
    for name, column in good.columns.items():
        assert np.array_equal(got.columns[name][:tenth], column[:tenth], equal_nan=True), name
        assert np.array_equal(got.columns[name][-tenth:], column[-tenth:], equal_nan=True), name


@pytest.mark.parametrize("command", [("plot", "--figure", "4"), ("log", "export", "--format", "csv")])
def test_the_commands_warn_of_a_damaged_log_with_the_count(damaged, tmp_path, command):
    log, bad, _ = damaged
    lost = read_log(str(log)).frames - read_log(str(bad)).frames
    out = tmp_path / ("x.png" if command[0] == "plot" else "x.csv")
    args = ([command[0], bad, *command[1:]] if command[0] == "plot" else [*command[:2], bad, *command[2:]])
    res = quadsitl(*args, "-o", out)
    assert res.returncode == 0 and "Traceback" not in res.stderr, res.stderr[-3000:]
    assert f"warning: {bad}: damaged log: {lost} corrupt records skipped" in res.stderr, res.stderr
    assert out.exists()
    if command[0] == "log":
        rows = out.read_text().splitlines()[1:]
        assert len(rows) == len(read_log(str(bad)).time_us) > len(read_log(str(log)).time_us) - lost
    clean = quadsitl(*[log if a == bad else a for a in args], "-o", out)
    assert clean.returncode == 0 and "warning" not in clean.stderr, clean.stderr


def test_lost_records_from_bytes_and_sequence_numbers():
    assert lost_records(0, 0) == 0
    assert lost_records(3, 500) == 3                           # the sequence numbers say it
    assert lost_records(3, 300 * 288) == 3 + 2 * 256             # 300 full-size records at least
    assert lost_records(2, 1000 * 288) == 2 + 256 * 4          # a burst longer than the sequence wraps
    assert lost_records(0, 20) == 1                            # bytes inserted or cut: at least one


def test_one_table_check_names_the_file_and_the_key_path():
    where = "s.toml: [firmware.schedule #2]"
    with pytest.raises(tables.TableError, match=r"^s.toml: \[firmware.schedule #2\] unknown key 'x'; allowed: a, b$"):
        tables.table(where, {"x": 1}, ("a", "b"))
    with pytest.raises(tables.TableError, match=r"\[firmware.schedule #2\] missing key\(s\) b"):
        tables.table(where, {"a": 1}, ("a", "b"), required=("b",))
    with pytest.raises(tables.TableError, match=r"\[firmware.schedule #2\] must be a table, got list"):
        tables.table(where, [1], ("a",))
    with pytest.raises(tables.TableError, match=r"#2\] target_m\[1\]: expected a number, got str 'n'"):
        tables.vector(where, "target_m", [1.0, "n", 2.0], 3)
    with pytest.raises(tables.TableError, match=r"#2\] t_s = -1: outside allowed range \[0, inf\] s"):
        tables.number(where, "t_s", -1, 0.0, unit="s")
    assert tables.depth({"a": [[1], {"b": []}]}) == 4 and tables.depth(1) == 0
    nested: list = []
    for _ in range(5000):
        nested = [nested]
    assert tables.depth(nested) == 5001                                # no recursion


def test_the_three_readers_share_the_table_check(tmp_path):
    """The scenario's plant side, its firmware side and its mission: each its own error, one message."""
    from fc_firmware.parameters.config import ConfigError, load_firmware_table
    from fc_firmware.navigator.mission import plan
    from fc_firmware.parameters.param_table import make_param_table
    from sitl_plant.scenario import ScenarioError, load
    f = tmp_path / "s.toml"
    for text, error, read in (("[plant]\nmass = 1\n", ScenarioError, load),
                              ("[[firmware.schedule]]\nt_s = 1\nwhen = 2\n", ConfigError,
                               lambda p: load_firmware_table(make_param_table(), str(p))),
                              ("[[mission.items]]\ncommand = 'rtl'\nwhen = 2\n", plan.PlanError,
                               lambda p: plan.load_file(str(p), make_param_table()))):
        f.write_text(text)
        with pytest.raises(error, match=rf"^{re.escape(str(f))}: \[[^]]+\] unknown key '(mass|when)'; allowed: ") as info:
            read(f)
        assert isinstance(info.value, tables.TableError)
