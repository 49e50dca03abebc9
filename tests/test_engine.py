"""The in-process engine (gcs_tools.engine): the same flight as the two-process lockstep, byte for byte."""
from __future__ import annotations

import random
import subprocess
import sys

import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from conftest import ROOT, SCENARIOS
from gcs_tools.engine import FlightFailed, fly_inprocess
from simlink.framing import new_mav, statustext
from simlink.wire import through_wire
from sitl_plant import scenario as scenario_mod

#: shipped scenarios too long to fly whole in CI, flown this long in both engines
SHORTENED_S = {"hover": 20.0}


@pytest.mark.parametrize("name", scenario_mod.shipped())
def test_inprocess_log_is_byte_identical_to_the_two_process_lockstep(name, flown, tmp_path):
    duration = SHORTENED_S.get(name)
    extra = ("--duration", str(duration)) if duration else ()
    two_process = flown(name, *extra).read_bytes()
    log = tmp_path / f"{name}.tlog"
    summary = fly_inprocess(SCENARIOS / f"{name}.toml", str(log), duration_s=duration, progress_s=1000)
    one_process = log.read_bytes()
    assert len(one_process) > 1000 and summary.samples > 0
    assert one_process == two_process, f"{name}: logs differ from byte {_first_difference(one_process, two_process)}"


def _first_difference(a: bytes, b: bytes) -> int:
    return next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))


def _decoded(msg):
    """``msg`` through pymavlink's own frame encoder and parser: what a MAVLink receiver gets."""
    frame = msg.pack(new_mav(1, 1))
    out = mavlink2.MAVLink(None).parse_buffer(frame)
    assert out and len(out) == 1
    return out[0]


def _fields(msg):
    return {name: getattr(msg, name) for name in msg.get_fieldnames()}


def test_through_wire_gives_the_values_and_types_pymavlink_decodes():
    rng = random.Random(3)
    for _ in range(200):
        f = [rng.uniform(-1e4, 1e4) for _ in range(16)]
        msgs = [
            mavlink2.MAVLink_hil_sensor_message(rng.randrange(2**63), *f[:13], 0x1FFF, 0),
            mavlink2.MAVLink_hil_state_quaternion_message(
                rng.randrange(2**63), f[:4], *f[4:7], rng.randrange(-2**31, 2**31), rng.randrange(-2**31, 2**31),
                rng.randrange(-2**31, 2**31), *(rng.randrange(-32768, 32768) for _ in range(3)),
                rng.randrange(65536), rng.randrange(65536), *(rng.randrange(-32768, 32768) for _ in range(3))),
            mavlink2.MAVLink_hil_actuator_controls_message(rng.randrange(2**63), f, rng.randrange(256),
                                                           rng.randrange(2**63)),
            *statustext(rng.randrange(8), "plant event: " + "x" * rng.randrange(80), rng.randrange(1, 65536)),
        ]
        for msg in msgs:
            got, want = through_wire(msg), _decoded(msg)
            assert type(got) is type(want)
            assert _fields(got) == _fields(want)
            for name, value in _fields(want).items():          # float32 values, ints stay ints, text stays str
                assert type(getattr(got, name)) is type(value), name
    # the float fields really are rounded to float32: 0.1 does not survive
    assert through_wire(mavlink2.MAVLink_hil_actuator_controls_message(0, [0.1] * 16, 0, 0)).controls[0] != 0.1


def test_a_parameter_the_firmware_refuses_is_a_failed_flight(tmp_path):
    with pytest.raises(FlightFailed, match="ATT_MODE"):
        fly_inprocess(SCENARIOS / "fig4.toml", str(tmp_path / "x.tlog"), params=["ATT_MODE=7"])


def test_run_inprocess_flies_and_refuses_what_it_cannot_do(tmp_path):
    log = tmp_path / "fig4.tlog"
    cmd = [sys.executable, "-m", "gcs_tools.cli", "run", "fig5_1x", "--inprocess", "--log", str(log),
           "--progress-s", "1000"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "real-time factor" in res.stderr and log.stat().st_size > 1000
    for extra, refused in ((["--gcs"], "--gcs without --realtime"), (["--instances", "2"], "--instances without --realtime"),
                           (["--realtime", "--plant-stats", str(tmp_path / "p.json")], "--plant-stats"),
                           (["--realtime", "--sched", "fifo"], "--sched fifo")):
        res = subprocess.run(cmd + extra, capture_output=True, text=True, timeout=60, cwd=ROOT)
        assert res.returncode == 2, extra
        assert f"--inprocess cannot take {refused}" in res.stderr and "Traceback" not in res.stderr, res.stderr


def test_a_lockstep_stall_is_reported_but_kept_out_of_the_log(tmp_path):
    """A stall depends on the machine's speed, not on the flight: in lockstep it is reported (stderr,
    GCS) and the onboard log stays the flight's alone (same bytes on a loaded machine)."""
    from fc_firmware import main as fc_main
    from fc_firmware.vehicle.firmware_process import FirmwareProcess
    from gcs_tools.engine import firmware_args
    from gcs_tools.logread import read_log

    log = tmp_path / "stall.tlog"
    args = firmware_args(SCENARIOS / "fig4.toml", str(log), (), 1000)
    ap, schedule = fc_main.build_controller(args)
    fw = FirmwareProcess(args, ap, schedule)
    fw.event(0, "a flight event")
    fw.watch.heard(time.monotonic() - 0.2)    # the last sample 0.2 s ago ...
    fw._check_silence()                       # ... what the loop calls when the drained link is quiet
    fw.close()
    texts = [e.text for e in read_log(str(log)).statustexts]
    assert texts == ["a flight event"]


def test_the_log_kept_in_memory_is_what_read_log_reads_from_the_file_written_beside_it(tmp_path):
    """quadsitl check judges on the memory (fly_and_keep): columns, texts, stored plans and their origin."""
    import numpy as np

    from gcs_tools.engine import fly_and_keep
    from gcs_tools.logread import read_log

    log = tmp_path / "m.tlog"
    summary, data = fly_and_keep(SCENARIOS / "mission_square.toml", str(log))
    disk = read_log(str(log))
    assert summary.samples == data.time_us.size == disk.time_us.size > 0
    assert data.columns.keys() == disk.columns.keys()
    for name in disk.columns:
        assert np.array_equal(data[name], disk[name], equal_nan=True), name
    assert data.statustexts == disk.statustexts and data.events == disk.events
    assert disk.plans and disk.origin is not None and data.origin == disk.origin
    def plans(d):       # repr: NaN fields (a yaw left to the vehicle) compare equal
        return [(p.time_us, p.mission_type, [repr(m.to_dict()) for m in p.items]) for p in d.plans]
    assert plans(data) == plans(disk)


def test_run_inprocess_judges_the_flight_without_reading_its_log_back(tmp_path, monkeypatch, capsys):
    """``run --inprocess`` judges the expectations on the records kept as they were written (TeeLog):
    the same table as judging the file, and no reading of the file after the flight."""
    from gcs_tools import cli, logread, report

    log = tmp_path / "fig5.tlog"
    assert cli.main(["run", "fig5_1x", "--inprocess", "--log", str(log), "--progress-s", "1000"]) == 0
    kept = capsys.readouterr().out
    assert "PASS" in kept
    sc = __import__("sitl_plant.scenario", fromlist=["load"]).load(SCENARIOS / "fig5_1x.toml")
    from gcs_tools import expectations
    read_back = report.table([report.assess(sc, expectations.for_scenario(sc), log)])
    assert read_back in kept

    def no_reading(*_a, **_k):
        raise AssertionError("the log was read back")
    monkeypatch.setattr(report, "read_log", no_reading)
    monkeypatch.setattr(logread, "read_log", no_reading)
    assert cli.main(["run", "fig5_1x", "--inprocess", "--log", str(tmp_path / "again.tlog"),
                     "--progress-s", "1000"]) == 0
    assert read_back in capsys.readouterr().out


class _Writes:
    """A stdout that keeps each write as it was made."""

    def __init__(self) -> None:
        self.writes: list[str] = []

    def write(self, text: str) -> int:
        self.writes.append(text)
        return len(text)

    def flush(self) -> None:
        pass


@pytest.mark.parametrize("named, prefix", [(False, "t="), (True, "vehicle 3: t=")])
def test_status_and_closing_lines_name_the_vehicle_only_when_asked_each_in_one_write(tmp_path, monkeypatch, capsys, named, prefix):
    """A fleet's vehicles print their status lines into one output: each then begins with its
    vehicle (the firmware's --name-vehicle), and each line is one write with its newline (two
    processes writing into one pipe interleave between writes); a vehicle alone keeps the plain line."""
    from gcs_tools.engine import InProcessFlight
    out = _Writes()
    monkeypatch.setattr(sys, "stdout", out)
    InProcessFlight(SCENARIOS / "default.toml", str(tmp_path / "n.tlog"), duration_s=2.0, progress_s=1.0,
                    instance=2, named=named).run()
    status = [w for w in out.writes if "Jx_hat=" in w]
    assert len(status) == 2, out.writes                                                  # t = 0 and 1 s
    assert all(w.startswith(prefix) and w.endswith(" armed\n") and w.count("\n") == 1 for w in status), status
    done = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("fc: done: ")]
    assert len(done) == 1 and done[0].startswith("fc: done: vehicle=3, " if named else "fc: done: iterations="), done
