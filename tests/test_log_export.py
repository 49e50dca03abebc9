"""`quadsitl log export`: a flown log as CSV, Parquet and ULog, read back with csv, pyarrow and
pyulog and compared value for value with gcs_tools.logread.read_log; the ULog writer alone; bad input."""
from __future__ import annotations

import csv
import io
import struct
import subprocess
import sys
import tomllib

import numpy as np
import pyarrow.parquet as pq            # the export extra, also in the test extra
import pytest
from pyulog import ULog
from pyulog.info import show_info

from conftest import ROOT, run_sitl
from fc_firmware.logger.flightlog import ARRAYS, FlightLog
from fc_firmware.parameters.param_table import make_param_table
from gcs_tools import cli, logread, px4_topics, ulog
from gcs_tools.logexport import TOPICS, events_path
from gcs_tools.logread import StatusText, read_log

# A 1 s flight whose log has every array, events before and after arming, and a schedule text
# longer than one STATUSTEXT (sent as two chunks).
SCENARIO = """\
[scenario]
name = "export"
duration_s = 1.0

[plant]
ground_z_m = 0.0

[firmware.params]
ATT_MODE = 1
MIAC_LAMBDA = 0.995
EST_SOURCE = 1                 # the onboard estimator: the log has its array too

[[firmware.schedule]]
t_s = 0.1
command = "takeoff"            # refused: disarmed

[[firmware.schedule]]
t_s = 0.2
command = "arm"

[[firmware.schedule]]
t_s = 0.3
command = "takeoff"

[[firmware.schedule]]
t_s = 0.5
params = { SUP_ERR_DEG = 12.0, YAW_KP = 0.125, MIAC_EXC_S = 0.25 }
"""


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    base = tmp_path_factory.mktemp("export")
    scenario = base / "export.toml"
    scenario.write_text(SCENARIO)
    log = base / "export.tlog"
    res = run_sitl(scenario, log)
    assert res.returncode == 0, res.stderr[-3000:]
    d = read_log(str(log))
    assert len(d.time_us) == 100 and set(d.columns) == {c for f in ARRAYS.values() for c in f}
    assert any(len(e.text) > logread.STATUSTEXT_LEN for e in d.statustexts)     # a joined text is exported
    return scenario, log, d


def export(*args: str) -> int:
    return cli.main(["log", "export", *map(str, args)])


def assert_same(got: np.ndarray, want: np.ndarray, name: str) -> None:
    """Bit for bit as float64 and as float32 (NaN equal to NaN)."""
    got = np.asarray(got, dtype=np.float64)
    assert got.shape == want.shape, name
    np.testing.assert_array_equal(got, want, err_msg=name)
    np.testing.assert_array_equal(got.astype(np.float32).view(np.uint32), want.astype(np.float32).view(np.uint32),
                                  err_msg=name)


def test_read_log_joins_statustext_chunks(tmp_path):
    log = FlightLog(str(tmp_path / "t.tlog"))
    long_text = "x" * 50 + "y" * 50 + "z" * 7           # three chunks
    exact = "e" * 100                                     # two full chunks, no terminator
    log.event(5, long_text, 4)
    log.event(5, "a" * 50, 6)                             # exactly one message
    log.event(5, "short", 2)
    values = [(0.5,) * len(f) for f in ARRAYS.values()]
    log.record(10, *values)
    log.event(20, exact, 3)
    log.record(20, *values)
    log.close()
    d = read_log(str(tmp_path / "t.tlog"))
    assert d.statustexts == [StatusText(5, 4, long_text), StatusText(5, 6, "a" * 50), StatusText(5, 2, "short"),
                             StatusText(20, 3, exact)]
    # events (unchanged): one per STATUSTEXT message
    assert d.events == [(5, "x" * 50), (5, "y" * 50), (5, "z" * 7), (5, "a" * 50), (5, "short"),
                        (20, "e" * 50), (20, "e" * 50)]
    assert list(d.time_us) == [10, 20]


@pytest.mark.parametrize("name", ["f.log", "f.bin", "bin/f.tlog", "a:b.tlog", "f"])
def test_read_log_reads_a_tlog_whatever_its_name(flight, tmp_path, name):
    """pymavlink's mavlink_connection picks a reader by the name (a DataFlash log for .log and .bin,
    a socket for a colon, a child process for /bin/); read_log always reads a .tlog."""
    _, log, d = flight
    copy = tmp_path / name
    copy.parent.mkdir(exist_ok=True)
    copy.write_bytes(log.read_bytes())
    got = read_log(str(copy))
    assert got.time_us.tolist() == d.time_us.tolist() and got.statustexts == d.statustexts
    assert all(np.array_equal(got[n], d[n], equal_nan=True) for n in d.columns)


def test_csv_round_trip(flight, tmp_path):
    _, log, d = flight
    out = tmp_path / "f.csv"
    assert export(log, "--format", "csv", "-o", out) == 0
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["time_us", "t_s", *d.columns]
    body = rows[1:]
    assert len(body) == len(d.time_us)
    assert [int(r[0]) for r in body] == d.time_us.tolist()
    assert_same(np.array([float(r[1]) for r in body]), d.t, "t_s")
    for j, name in enumerate(d.columns, start=2):
        assert_same(np.array([float(r[j]) for r in body]), d[name], name)
    with open(events_path(out), newline="") as f:
        ev = list(csv.reader(f))
    assert ev[0] == ["time_us", "t_s", "severity", "text"]
    assert [(int(a), float(b), int(c), t) for a, b, c, t in ev[1:]] == \
        [(e.time_us, e.time_us / 1e6, e.severity, e.text) for e in d.statustexts]


def test_parquet_round_trip(flight, tmp_path):
    _, log, d = flight
    out = tmp_path / "f.parquet"
    assert export(log, "--format", "parquet", "-o", out) == 0
    table = pq.read_table(out)
    assert table.column_names == ["time_us", "t_s", *d.columns]
    assert str(table.schema.field("time_us").type) == "int64"
    assert table.column("time_us").to_pylist() == d.time_us.tolist()
    assert_same(table.column("t_s").to_numpy(), d.t, "t_s")
    for name in d.columns:
        assert str(table.schema.field(name).type) == "float", name          # the log's own float32
        assert_same(table.column(name).to_numpy(), d[name], name)
    assert table.schema.metadata[b"quadsitl.source_log"] == log.name.encode()
    ev = pq.read_table(events_path(out)).to_pylist()
    assert ev == [{"time_us": e.time_us, "t_s": e.time_us / 1e6, "severity": e.severity, "text": e.text}
                  for e in d.statustexts]


def walk(data: bytes) -> list[tuple[str, int, bytes]]:
    """(type, size, payload) of every ULog message after the 16-byte header; they must end at the file's end."""
    assert data[:7] == ulog.MAGIC and data[7] == 1
    out, i = [], 16
    while i < len(data):
        size, kind = struct.unpack_from("<HB", data, i)
        out.append((chr(kind), size, data[i + 3:i + 3 + size]))
        i += 3 + size
    assert i == len(data)
    return out


def test_ulog_round_trip(flight, tmp_path, capsys):
    scenario, log, d = flight
    out = tmp_path / "f.ulg"
    assert export(log, "--format", "ulog", "-o", out, "--scenario", scenario, "--param", "yaw_kp=0.2") == 0
    u = ULog(str(out))
    assert not u.file_corruption
    assert sorted(x.name for x in u.data_list) == sorted([*TOPICS.values(), *px4_topics.SCHEMAS])
    for array_id, fields in ARRAYS.items():
        ds = u.get_dataset(TOPICS[array_id])
        assert [f.field_name for f in ds.field_data] == ["timestamp", *fields]
        assert all(f.type_str == "float" for f in ds.field_data[1:])
        assert ds.data["timestamp"].tolist() == d.time_us.tolist()
        for name in fields:
            assert_same(ds.data[name], d[name], name)
    assert u.start_timestamp == d.time_us[0]
    level = {0: "EMERGENCY", 1: "ALERT", 2: "CRITICAL", 3: "ERROR", 4: "WARNING", 5: "NOTICE", 6: "INFO", 7: "DEBUG"}
    assert [(m.timestamp, m.log_level_str(), m.message) for m in u.logged_messages] == \
        [(e.time_us, level[e.severity], e.text) for e in d.statustexts]
    assert u.msg_info_dict == {"sys_name": "quadsitl", "ver_hw": "SITL", "ver_sw": u.msg_info_dict["ver_sw"],
                               "quadsitl_source_log": log.name, "quadsitl_scenario": str(scenario)}
    # parameters: the table's defaults, the scenario's [firmware.params], then --param (independently here)
    table = make_param_table()
    given = tomllib.loads(SCENARIO)["firmware"]["params"] | {"YAW_KP": 0.2}
    assert set(u.initial_parameters) == {p.name for p in table}
    for p in table:
        want = given.get(p.name, p.default)
        got = u.initial_parameters[p.name]
        if p.integer:
            assert isinstance(got, int) and got == want, p.name
        else:
            assert isinstance(got, float) and np.float32(got) == np.float32(want), p.name
    assert u.has_default_parameters
    defaults = u.get_default_parameters(0)
    assert set(defaults) == set(given)
    assert all(np.float32(defaults[n]) == np.float32(table.spec(n).default) for n in given)
    # what ulog_info prints
    show_info(u, verbose=False)
    text = capsys.readouterr().out
    assert "sys_name: quadsitl" in text and "duration: 0:00:00" in text
    for name in TOPICS.values():
        assert any(line.split()[:1] == [name] and line.split()[-2:-1] == [str(len(d.time_us))]
                   for line in text.splitlines()), (name, text)
    # the order PlotJuggler's reader needs: flag bits first (40 bytes), definitions, every
    # subscription before any data or string, then data and strings in time order
    msgs = walk(out.read_bytes())
    kinds = "".join(k for k, _, _ in msgs)
    assert kinds[0] == "B" and msgs[0][1] == 40 and msgs[0][2][0] == ulog.COMPAT_DEFAULT_PARAMETERS
    first_a = kinds.index("A")
    n = len(TOPICS) + len(px4_topics.SCHEMAS)         # this flight's log has every array (EST_SOURCE 1)
    assert set(kinds[1:first_a]) == {"F", "I", "P", "Q"} and kinds[first_a:first_a + n] == "A" * n
    assert set(kinds[first_a + n:]) == {"D", "L"}
    stamps = [struct.unpack_from("<Q", p, 2 if k == "D" else 1)[0] for k, _, p in msgs[first_a + n:]]
    assert stamps == sorted(stamps)
    rows = len(TOPICS) * len(d.time_us) + sum(len(u.get_dataset(name).data["timestamp"]) for name in px4_topics.SCHEMAS)
    assert kinds.count("D") == rows and kinds.count("L") == len(d.statustexts)


ULOG_TYPES = {"<f4": "float", "<f8": "double", "bool": "bool", "i1": "int8_t", "u1": "uint8_t", "<i2": "int16_t",
              "<u2": "uint16_t", "<i4": "int32_t", "<u4": "uint32_t", "<u8": "uint64_t"}


def test_ulog_px4_topics(flight, tmp_path):
    """PX4's standard topics beside the project's: every field of PX4's definitions, values from the log."""
    scenario, log, d = flight
    out = tmp_path / "px4.ulg"
    assert export(log, "--format", "ulog", "-o", out, "--scenario", scenario) == 0
    u = ULog(str(out))
    for name in px4_topics.SCHEMAS:
        ds = u.get_dataset(name)
        want = ["timestamp"] + [f"{f}[{i}]" if n else f for f, _, n in px4_topics.fields(name)
                                for i in (range(n) if n else [0])]
        assert [f.field_name for f in ds.field_data] == want, name
        types = {f: t for f, t, _ in px4_topics.fields(name)}
        for f in ds.field_data[1:]:
            assert f.type_str == ULOG_TYPES[types[f.field_name.split("[")[0]]], (name, f.field_name)
        every_ms = px4_topics.INTERVALS_MS[name]        # PX4's logger intervals: a row per interval
        assert len(ds.data["timestamp"]) == (len(d.time_us) if every_ms == 0 else 1000 // every_ms), name
        assert ds.data["timestamp"].tolist() == d.time_us[px4_topics.logged_rows(d.time_us, every_ms)].tolist()
    def col(topic: str, name: str) -> np.ndarray:       # the log's column at the topic's rows
        return d[name][px4_topics.logged_rows(d.time_us, px4_topics.INTERVALS_MS[topic])]

    att = u.get_dataset("vehicle_attitude").data
    w, x, y, z = (att[f"q[{i}]"].astype(np.float64) for i in range(4))
    np.testing.assert_allclose(w * w + x * x + y * y + z * z, 1.0, atol=1e-6)
    np.testing.assert_allclose(np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)), col("vehicle_attitude", "roll_rad"), atol=1e-5)
    np.testing.assert_allclose(np.arcsin(2 * (w * y - z * x)), col("vehicle_attitude", "pitch_rad"), atol=1e-5)
    np.testing.assert_allclose(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)), col("vehicle_attitude", "yaw_rad"), atol=1e-5)
    lpos = u.get_dataset("vehicle_local_position").data
    for px4, ours in (("x", "north_m"), ("y", "east_m"), ("z", "z_m"), ("vx", "vn_m_s"), ("vz", "vd_m_s")):
        assert_same(lpos[px4], col("vehicle_local_position", ours), px4)
    assert lpos["ref_lat"][0] == pytest.approx(47.397742) and lpos["xy_global"].all()
    gpos = u.get_dataset("vehicle_global_position").data
    np.testing.assert_allclose(gpos["alt"], 488.0 - col("vehicle_global_position", "z_m"), atol=1e-3)
    np.testing.assert_allclose(gpos["lat"], 47.397742 + np.degrees(col("vehicle_global_position", "north_m") / 6_371_000.0), atol=1e-9)
    motors = u.get_dataset("actuator_motors").data
    armed = col("actuator_motors", "armed") > 0.5
    assert armed.any() and (~armed).any()               # the flight arms during the log
    for i in range(4):
        c = motors[f"control[{i}]"]
        assert np.isnan(c[~armed]).all() and ((c[armed] >= 0) & (c[armed] <= 1)).all()
        np.testing.assert_allclose(c[armed], col("actuator_motors", f"omega{i + 1}_rad_s")[armed] / make_param_table()["MOT_OMEGA_MAX"],
                                   rtol=1e-6)
    assert all(np.isnan(motors[f"control[{i}]"]).all() for i in range(4, 12))
    status = u.get_dataset("vehicle_status").data
    armed_s = col("vehicle_status", "armed") > 0.5
    assert (status["arming_state"] == np.where(armed_s, 2, 1)).all()
    assert 17 in set(status["nav_state"].tolist())      # the scenario's take-off: AUTO.TAKEOFF
    first_armed = d.time_us[np.argmax(d["armed"] > 0.5)]
    assert set(status["armed_time"][armed_s].tolist()) == {first_armed}
    bat = u.get_dataset("battery_status").data
    assert_same(bat["voltage_v"], col("battery_status", "battery_v"), "voltage_v")
    assert np.isnan(bat["temperature"]).all() and (bat["connected"] == 1).all()
    land = u.get_dataset("vehicle_land_detected").data
    assert (land["landed"] == (col("vehicle_land_detected", "landed_state") == 1)).all()
    sens = u.get_dataset("sensor_combined").data
    ang = u.get_dataset("vehicle_angular_velocity").data
    tilt = np.maximum(np.abs(d["roll_rad"]), np.abs(d["pitch_rad"]))
    assert tilt.max() < 0.05                            # nearly level: body z is down
    accel = [np.gradient(d[v], d.t) for v in ("vn_m_s", "ve_m_s", "vd_m_s")]
    down_force = accel[2] - 9.80665                     # specific force = acceleration - gravity
    bound = 1e-3 + tilt * 1.5 * (np.abs(accel[0]) + np.abs(accel[1])) + tilt ** 2 * np.abs(down_force)
    assert (np.abs(sens["accelerometer_m_s2[2]"] - down_force) <= bound).all()
    at_av = px4_topics.logged_rows(d.time_us, px4_topics.INTERVALS_MS["vehicle_angular_velocity"])
    assert (np.abs(sens["gyro_rad[0]"][at_av] - (ang["xyz[0]"] + d["gyro_bias_x_rad_s"][at_av])) < 1e-5).all()
    av = lambda name: col("vehicle_angular_velocity", name)      # noqa: E731
    bound = np.abs(av("yaw_rate_rad_s") * np.sin(av("pitch_rad"))) + 1e-5
    assert (np.abs(ang["xyz[0]"] - av("roll_rate_rad_s")) <= bound).all()
    est = u.get_dataset("estimator_status").data
    assert (est["solution_status_flags"] == col("estimator_status", "est_flags")).all()
    assert_same(est["pos_test_ratio"], col("estimator_status", "gps_pos_test_ratio"), "pos_test_ratio")


def test_ulog_without_scenario_has_no_parameters_and_is_reproducible(flight, tmp_path):
    _, log, d = flight
    a, b = tmp_path / "a.ulg", tmp_path / "b.ulg"
    assert export(log, "--format", "ulog", "-o", a) == 0
    assert export(log, "--format", "ulog", "-o", b) == 0
    assert a.read_bytes() == b.read_bytes()
    u = ULog(str(a))
    assert u.initial_parameters == {} and not u.has_default_parameters
    assert "quadsitl_scenario" not in u.msg_info_dict


def test_default_output_names_and_summary(flight, tmp_path, capsys):
    _, log, d = flight
    copy = tmp_path / "x.tlog"
    copy.write_bytes(log.read_bytes())
    assert export(copy, "--format", "csv") == 0
    assert (tmp_path / "x.csv").is_file() and (tmp_path / "x.events.csv").is_file()
    out = capsys.readouterr().out
    assert f"{len(d.time_us)} records" in out and f"{len(d.columns)} columns" in out
    assert f"{len(d.statustexts)} events" in out
    assert export(copy, "--format", "ulog") == 0 and (tmp_path / "x.ulg").is_file()
    assert export(copy, "--format", "parquet") == 0 and (tmp_path / "x.events.parquet").is_file()
    assert not list(tmp_path.glob(".*tmp*"))                                 # no temporary file left behind


def test_progress_lines(flight, tmp_path, capsys, monkeypatch):
    _, log, d = flight
    monkeypatch.setattr(logread, "PROGRESS_RECORDS", 30)
    assert export(log, "--format", "csv", "-o", tmp_path / "p.csv") == 0
    err = capsys.readouterr().err
    assert [line.rsplit(": ", 1)[-1] for line in err.splitlines()] == ["30 records read", "60 records read",
                                                                      "90 records read"]


def test_ulog_writer_alone():
    """Float64 columns, strings before the first and after the last row, and the writer's refusals."""
    t = np.array([100, 200, 300], dtype=np.uint64)
    x = np.array([0.1, np.nan, -np.inf])                  # float64: not float32 values
    y = np.array([1.5, 2.5, 3.5], dtype=np.float32)
    strings = [ulog.LoggedString(400, 7, "after"), ulog.LoggedString(50, 0, "before"),
               ulog.LoggedString(200, 5, "at 200")]
    f = io.BytesIO()
    size = ulog.write(f, [ulog.Topic("a", t, {"x": x}), ulog.Topic("b/c", t, {"y": y})], strings,
                      info={"n": -3, "s": "é"}, params={"P_I": 7, "P_F": 0.25})
    raw = f.getvalue()
    assert size == len(raw)
    u = ULog(io.BytesIO(raw))
    a, b = u.get_dataset("a"), u.get_dataset("b/c")
    assert a.field_data[1].type_str == "double" and b.field_data[1].type_str == "float"
    np.testing.assert_array_equal(a.data["x"], x)
    np.testing.assert_array_equal(b.data["y"], y)
    assert a.data["timestamp"].tolist() == [100, 200, 300] and u.start_timestamp == 100
    assert [(m.timestamp, m.log_level, m.message) for m in u.logged_messages] == \
        [(50, ord("0"), "before"), (200, ord("5"), "at 200"), (400, ord("7"), "after")]
    assert u.msg_info_dict == {"n": -3, "s": "é"} and u.initial_parameters == {"P_I": 7, "P_F": 0.25}
    kinds = [k for k, _, _ in walk(raw)]
    assert kinds[-9:] == ["L", "D", "D", "L", "D", "D", "D", "D", "L"]     # each string before its row
    with pytest.raises(ValueError, match="letters"):
        ulog.Topic("a b", t, {"x": x})
    with pytest.raises(ValueError, match="reserved"):
        ulog.Topic("a", t, {"timestamp": x})
    with pytest.raises(ValueError, match="ULog type"):
        ulog.Topic("a", t, {"x": np.arange(3) * 1j})
    with pytest.raises(ValueError, match="ULog type"):
        ulog.Topic("a", t, {"x": np.zeros((3, 2, 2), np.float32)})
    with pytest.raises(ValueError, match="rows"):
        ulog.Topic("a", t, {"x": x[:2]})
    with pytest.raises(ValueError, match="non-decreasing"):
        ulog.Topic("a", t[::-1].copy(), {"x": x})
    f = io.BytesIO()                                     # topics at their own rates: interleaved by time
    ulog.write(f, [ulog.Topic("a", t, {"x": x}), ulog.Topic("b", t[1:] - 1, {"y": y[1:], "q": np.eye(2, 3)})],
               [ulog.LoggedString(199, 6, "s")])
    u = ULog(io.BytesIO(f.getvalue()))
    assert u.get_dataset("b").data["timestamp"].tolist() == [199, 299]
    assert u.get_dataset("b").data["q[1]"].tolist() == [0.0, 1.0]
    rows = [(k, struct.unpack_from("<Q", p, 2 if k == "D" else 1)[0]) for k, _, p in walk(f.getvalue()) if k in "DL"]
    assert rows == [("D", 100), ("L", 199), ("D", 199), ("D", 200), ("D", 299), ("D", 300)]
    with pytest.raises(ValueError, match="severity"):
        ulog.write(io.BytesIO(), [ulog.Topic("a", t, {"x": x})], [ulog.LoggedString(1, 8, "?")])


def fail(capsys, *args) -> str:
    """Run the export expecting a clear refusal (exit 2); its message."""
    assert export(*args) == 2
    err = capsys.readouterr().err
    assert err.startswith("quadsitl log export: ") and "Traceback" not in err
    return err


def test_bad_input(flight, tmp_path, capsys):
    scenario, log, _ = flight
    missing = tmp_path / "nope.tlog"
    assert f"{missing}: no such file" in fail(capsys, missing, "--format", "csv")
    assert "not a file" in fail(capsys, tmp_path, "--format", "csv")
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    assert f"{empty}: empty file" in fail(capsys, empty, "--format", "ulog")
    text = tmp_path / "notes.tlog"
    text.write_text("these are not MAVLink frames\n" * 200)
    assert f"{text}: not a quadsitl log, not MAVLink (no valid MAVLink frame): no firmware records" in fail(
        capsys, text, "--format", "parquet")
    noise = tmp_path / "noise.tlog"
    noise.write_bytes(np.random.default_rng(1).integers(0, 256, 20_000, dtype=np.uint8).tobytes())
    assert f"{noise}: not a quadsitl log, not MAVLink" in fail(capsys, noise, "--format", "csv")
    only_events = tmp_path / "events.tlog"
    flog = FlightLog(str(only_events))
    flog.event(0, "hello")
    flog.close()
    assert f"{only_events}: MAVLink (1 frames) but not a quadsitl onboard log: no firmware records" in fail(
        capsys, only_events, "--format", "csv")
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert f"cannot write {blocker / 'x.csv'}" in fail(capsys, log, "--format", "csv", "-o", blocker / "x.csv")
    assert "is a directory" in fail(capsys, log, "--format", "ulog", "-o", tmp_path)
    assert "overwrite the log" in fail(capsys, log, "--format", "ulog", "-o", log)
    assert "--format ulog" in fail(capsys, log, "--format", "csv", "--scenario", scenario)
    assert "give the scenario flown" in fail(capsys, log, "--format", "ulog", "--param", "YAW_KP=0.2")
    back = tmp_path / "back.tlog"                          # two runs' logs concatenated: time goes back
    back.write_bytes(log.read_bytes() * 2)
    assert f"{back}: cannot be written as ULog" in fail(capsys, back, "--format", "ulog", "-o", tmp_path / "b.ulg")
    assert "--scenario nope" in fail(capsys, log, "--format", "ulog", "--scenario", "nope")
    assert "--param 'NOPE=1': unknown parameter 'NOPE'" in fail(capsys, log, "--format", "ulog", "--scenario", scenario,
                                              "--param", "NOPE=1")
    with pytest.raises(SystemExit) as exc:
        export(log, "--format", "xlsx")
    assert exc.value.code == 2 and "invalid choice: 'xlsx'" in capsys.readouterr().err
    assert list(tmp_path.glob("*.csv")) == [] and not list(tmp_path.glob(".*tmp*"))


def test_command_line_errors_without_traceback(flight, tmp_path):
    """The installed command: a missing log, and Parquet without pyarrow (the extra to install)."""
    _, log, _ = flight
    res = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "log", "export", str(tmp_path / "nope.tlog"),
                          "--format", "ulog"], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert res.returncode == 2 and "no such file" in res.stderr and "Traceback" not in res.stderr
    hide = "import sys; sys.modules['pyarrow'] = None; from gcs_tools.cli import main; sys.exit(main(sys.argv[1:]))"
    res = subprocess.run([sys.executable, "-c", hide, "log", "export", str(log), "--format", "parquet",
                          "-o", str(tmp_path / "f.parquet")], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    assert "pip install 'quadsitl[export]'" in res.stderr
    assert not (tmp_path / "f.parquet").exists()
    help_text = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "log", "export", "--help"],
                               capture_output=True, text=True, cwd=ROOT, timeout=60).stdout
    assert "--format {csv,parquet,ulog}" in help_text
