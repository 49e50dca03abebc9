"""The sensors in the simulator: fault events at their time, the legacy truth-mode noise stream kept
exactly, deterministic and independent noise streams, the [sensors] schema, and the firmware
flying unchanged beside HIL_SENSOR and HIL_GPS it does not read."""
from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, SCENARIOS
from gcs_tools.engine import fly_inprocess
from gcs_tools.logread import read_log
from simlink.geo import PX4_SITL_HOME, GeoPoint, to_local
from simlink.rotation import euler_to_quat, rotation_matrix
from simlink.wire import through_wire
from sitl_plant import atmosphere, sensors as sensors_mod
from sitl_plant.scenario import ScenarioError, parse
from sitl_plant.simulator import Simulator

PERIOD_S = 0.01


def scenario(sensors=None, events=(), initial=None, plant=None, seed=3):
    data = {"scenario": {"seed": seed, "duration_s": 2.0}, "sensors": sensors or {}, "events": list(events),
            "initial": initial or {}, "plant": plant or {}}
    return parse(data, "<test>")


def fly(sc, n):
    """n samples with the motors off: per sample, the decoded messages by type, the event texts, the true state."""
    sim = Simulator(sc)
    out = []
    for _ in range(n):
        s = sim.sample()
        msgs = {m.get_type(): through_wire(m) for m in s.messages}
        out.append((msgs, [through_wire(t).text for t in s.texts], list(sim.vehicle.x)))
        sim.step()
    return out


def sample_of(t_s):
    return round(t_s / PERIOD_S)


def texts_at(run, prefix):
    """The samples whose event texts (STATUSTEXT chunks of up to 50 characters, joined) hold ``prefix``."""
    return [k for k, (_, texts, _) in enumerate(run) if f"plant event: {prefix}" in "".join(texts)]


IDEAL = {"model": "ideal"}


def test_gyro_bias_step_adds_to_the_gyro_from_its_sample():
    run = fly(scenario(IDEAL, [{"t_s": 0.3, "type": "gyro_bias_step", "bias_rad_s": [0.02, -0.01, 0.0]}],
                       initial={"rate_rad_s": [0.1, 0.0, 0.0]}), 60)
    k = sample_of(0.3)
    assert texts_at(run, "gyro bias step 0.02 -0.01 0 rad/s") == [k]
    for j, (m, _, x) in enumerate(run):
        s = m["HIL_SENSOR"]
        step = (0.02, -0.01, 0.0) if j >= k else (0.0, 0.0, 0.0)
        assert (s.xgyro, s.ygyro, s.zgyro) == pytest.approx([w + b for w, b in zip(x[7:10], step)], abs=1e-7)


def test_accel_clipping_reduces_the_range_from_its_sample():
    run = fly(scenario(IDEAL, [{"t_s": 0.2, "type": "accel_clipping", "range_m_s2": 5.0}], plant={"ground_z_m": 0.0}), 40)
    k = sample_of(0.2)
    assert texts_at(run, "accel range 5 m/s^2") == [k]
    z = [m["HIL_SENSOR"].zacc for m, _, _ in run]
    assert z[:k] == pytest.approx([-9.81] * k, abs=1e-5)          # resting on the ground: -g
    assert z[k:] == [-5.0] * (len(z) - k)


def test_baro_freeze_nan_and_recovery_at_their_samples():
    events = [{"t_s": 0.2, "type": "baro_fault", "fault": "freeze"}, {"t_s": 0.4, "type": "baro_fault", "fault": "nan"},
              {"t_s": 0.6, "type": "baro_fault", "fault": "none"}]
    run = fly(scenario(IDEAL, events), 80)                   # free fall: the altitude changes every sample
    f, n, ok = sample_of(0.2), sample_of(0.4), sample_of(0.6)
    assert [texts_at(run, f"baro fault {w}") for w in ("freeze", "nan", "none")] == [[f], [n], [ok]]
    p = [m["HIL_SENSOR"].abs_pressure for m, _, _ in run]
    alt = [m["HIL_SENSOR"].pressure_alt for m, _, _ in run]
    true_alt = [PX4_SITL_HOME.alt_m - x[12] for _, _, x in run]
    for j in list(range(f)) + list(range(ok, len(run))):
        assert alt[j] == pytest.approx(true_alt[j], abs=1e-3)
        assert p[j] == pytest.approx(atmosphere.pressure_hpa(true_alt[j]), rel=1e-6)
    assert p[f:n] == [p[f - 1]] * (n - f) and alt[f:n] == [alt[f - 1]] * (n - f)
    assert true_alt[n - 1] < true_alt[f] - 0.1                  # it did fall meanwhile
    assert all(math.isnan(v) for v in p[n:ok] + alt[n:ok] + [m["HIL_SENSOR"].temperature for m, _, _ in run[n:ok]])


def test_gps_loss_no_fix_and_return_at_their_samples():
    events = [{"t_s": 0.25, "type": "gps_fault", "fault": "lost"}, {"t_s": 0.55, "type": "gps_fault", "fault": "none"},
              {"t_s": 0.8, "type": "gps_fault", "fault": "no_fix"}]
    run = fly(scenario(IDEAL, events), 101)
    sent = {k: m["HIL_GPS"] for k, (m, _, _) in enumerate(run) if "HIL_GPS" in m}
    assert sorted(sent) == [0, 10, 20, 60, 70, 80, 90, 100]
    assert [texts_at(run, f"gps fault {w}") for w in ("lost", "none", "no_fix")] == [[25], [55], [80]]
    for k, g in sent.items():
        if k < 80:
            assert g.fix_type == 3 and g.satellites_visible == 10 and g.lat != 0
        else:
            assert (g.fix_type, g.satellites_visible, g.lat, g.lon, g.alt, g.eph) == (1, 0, 0, 0, 0, 65535)


@pytest.mark.parametrize("frame", ["body", "ned"])
def test_mag_disturbance_adds_its_field_from_its_sample(frame):
    field = [0.1, -0.05, 0.02]
    yaw = math.radians(90.0)
    run = fly(scenario(IDEAL, [{"t_s": 0.3, "type": "mag_disturbance", "field_gauss": field, "frame": frame}],
                       initial={"yaw_deg": 90.0}), 50)
    k = sample_of(0.3)
    assert texts_at(run, f"mag disturbance 0.1 -0.05 0.02 gauss ({frame})") == [k]
    R = np.array(rotation_matrix(*euler_to_quat(0.0, 0.0, yaw)))
    earth = np.array(sensors_mod.mag.MAG_NED_GAUSS)
    extra = np.array(field) if frame == "body" else R.T @ np.array(field)     # NED: seen turned by the yaw
    for j, (m, _, _) in enumerate(run):
        s = m["HIL_SENSOR"]
        want = R.T @ earth + (extra if j >= k else 0.0)
        assert [s.xmag, s.ymag, s.zmag] == pytest.approx(want, abs=1e-6)


def test_gps_in_the_simulator_reports_the_true_position_delay_earlier():
    sc = scenario({"model": "ideal", "gps": {"delay_s": 0.12}},
                  initial={"velocity_m_s": [3.0, -1.0, 0.0], "position_m": [5.0, 2.0, -10.0]})
    run = fly(sc, 61)
    for k, (m, _, _) in enumerate(run):
        if "HIL_GPS" not in m:
            continue
        g = m["HIL_GPS"]
        x = run[max(k - 12, 0)][2]
        north, east, down = to_local(PX4_SITL_HOME, GeoPoint(g.lat * 1e-7, g.lon * 1e-7, g.alt / 1000.0))
        assert (north, east, down) == pytest.approx(x[10:13], abs=0.011)     # 1e-7 deg, 1 mm quantised
        assert (g.vn, g.ve, g.vd) == tuple(round(v * 100) for v in x[0:3])
        assert g.time_usec == k * 10_000
    assert sum("HIL_GPS" in m for m, _, _ in run) == 7


def test_a_sample_sends_the_truth_first_and_the_imu_last():
    """EST_SOURCE 0 runs on HIL_STATE_QUATERNION, EST_SOURCE 1 on HIL_SENSOR (PX4): each finds the
    rest of its sample already received."""
    run = fly(scenario(), 11)
    orders = [list(m) for m, _, _ in run]
    assert orders[0] == orders[10] == ["HIL_STATE_QUATERNION", "HIL_GPS", "HIL_SENSOR"]
    assert orders[5] == ["HIL_STATE_QUATERNION", "HIL_SENSOR"]


# --- the legacy truth-mode noise and the independence of the streams --------------------------------

LEGACY = {"gyro_noise_rad_s": 0.002, "gyro_bias_rad_s": [0.002, -0.002, 0.001], "accel_noise_m_s2": 0.05,
          "attitude_noise_rad": 1e-4, "position_noise_m": 0.01}


def states(sensors, n=200, seed=3):
    return [m["HIL_STATE_QUATERNION"] for m, _, _ in fly(scenario(sensors, initial={"rate_rad_s": [0.2, -0.1, 0.05]},
                                                                  seed=seed), n)]


def test_hil_state_quaternion_is_the_legacy_stream_whatever_the_realistic_sensors_do():
    base = [m.to_dict() for m in states(LEGACY)]
    assert base == [m.to_dict() for m in states({**LEGACY, "model": "ideal"})]
    assert base == [m.to_dict() for m in states({**LEGACY, "imu": {"gyro_noise_density_rad_s_rthz": 0.01},
                                                 "gps": {"rate_hz": 5.0}, "baro": {"noise_pa": 20.0}})]


def test_legacy_noise_is_default_rng_draws_in_the_documented_order():
    """Recomputed independently: per sample gyro (3), accel (3), attitude (3), position (3) from default_rng(seed)."""
    seed, n = 3, 50
    got = states(LEGACY, n, seed)
    truth = [x for _, _, x in fly(scenario({"model": "ideal"}, initial={"rate_rad_s": [0.2, -0.1, 0.05]}, seed=seed), n)]
    rng = np.random.default_rng(seed)
    for m, x in zip(got, truth):
        gn = rng.normal(0.0, LEGACY["gyro_noise_rad_s"], 3)
        rng.normal(0.0, LEGACY["accel_noise_m_s2"], 3)
        rx, ry, rz = rng.normal(0.0, LEGACY["attitude_noise_rad"], 3)
        pn = rng.normal(0.0, LEGACY["position_noise_m"], 3)
        rates = np.array(x[7:10]) + LEGACY["gyro_bias_rad_s"] + gn
        assert [m.rollspeed, m.pitchspeed, m.yawspeed] == pytest.approx(rates, abs=1e-7)
        q0, q1, q2, q3 = x[3:7]
        dq = np.array([1.0, rx / 2, ry / 2, rz / 2])
        qm = np.array([q0 * dq[0] - q1 * dq[1] - q2 * dq[2] - q3 * dq[3], q0 * dq[1] + q1 * dq[0] + q2 * dq[3] - q3 * dq[2],
                       q0 * dq[2] - q1 * dq[3] + q2 * dq[0] + q3 * dq[1], q0 * dq[3] + q1 * dq[2] - q2 * dq[1] + q3 * dq[0]])
        assert m.attitude_quaternion == pytest.approx(qm / np.linalg.norm(qm), abs=1e-7)
        assert m.alt == round((PX4_SITL_HOME.alt_m - (x[12] + pn[2])) * 1000)


def sensor_streams(sensors, seed=3, n=100):
    run = fly(scenario(sensors, seed=seed), n)
    imu = [(m["HIL_SENSOR"].xgyro, m["HIL_SENSOR"].xacc, m["HIL_SENSOR"].xmag, m["HIL_SENSOR"].abs_pressure)
           for m, _, _ in run]
    fixes = [(m["HIL_GPS"].lat, m["HIL_GPS"].vn) for m, _, _ in run if "HIL_GPS" in m]
    return imu, fixes


def test_same_seed_same_sensor_noise_other_seed_other_noise():
    assert sensor_streams({}) == sensor_streams({})
    a, b = sensor_streams({}), sensor_streams({}, seed=4)
    assert all(x != y for x, y in zip(a[0][5], b[0][5]))


def test_each_sensor_draws_from_its_own_stream():
    imu_a, gps_a = sensor_streams({})
    imu_b, gps_b = sensor_streams({"gps": {"horizontal_noise_m": 2.0}, "baro": {"noise_pa": 5.0}})
    assert [r[:3] for r in imu_a] == [r[:3] for r in imu_b]          # gyro, accel, mag untouched
    assert [r[3] for r in imu_a] != [r[3] for r in imu_b] and gps_a != gps_b
    imu_c, gps_c = sensor_streams({"imu": {"gyro_noise_density_rad_s_rthz": 0.0}})
    assert gps_c == gps_a and [r[1:] for r in imu_c] == [r[1:] for r in imu_a]


# --- schema ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("sensors, events, match", [
    ({"imu": {"gyro_noise": 0.1}}, [], r"\[sensors.imu\] unknown key 'gyro_noise'; allowed: accel_bias_corr"),
    ({"lidar": {"x": 1}}, [], r"unknown section \[sensors.lidar\]; allowed: sensors.imu, sensors.baro"),
    ({"gps": {"rate_hz": 200.0}}, [], r"\[sensors.gps\] rate_hz = 200.0: outside allowed range \[1, 50\] Hz"),
    ({"gps": {"fix_type": 3.0}}, [], r"\[sensors.gps\] fix_type: expected an integer"),
    ({"imu": {"accel_scale_factor": [1.0, 1.0]}}, [], r"accel_scale_factor = \[1.0, 1.0\]: expected a list of 3 numbers"),
    ({"imu": {"gyro_range_rad_s": -1.0}}, [], r"gyro_range_rad_s = -1.0: outside allowed range \[0.1, 1000\] rad/s"),
    ({"baro": "loud"}, [], r"\[sensors.baro\] must be a table"),
    ({"model": "perfect"}, [], r"\[sensors\] model = 'perfect': expected one of realistic, ideal"),
    ({"gyro_noise": 0.1}, [], r"\[sensors\] unknown key 'gyro_noise'"),
    ({}, [{"t_s": 1.0, "type": "baro_fault", "fault": "melt"}], r"fault = 'melt': expected one of none, freeze, nan"),
    ({}, [{"t_s": 1.0, "type": "gps_fault"}], r"\[events #1 \(gps_fault\)\] missing key\(s\) fault"),
    ({}, [{"t_s": 1.0, "type": "mag_disturbance", "field_gauss": [0, 0, 1], "frame": "up"}], r"expected one of body, ned"),
    ({}, [{"t_s": 1.0, "type": "gyro_bias_step", "bias_rad_s": [0, 0, 20]}], r"bias_rad_s\[2\] = 20: outside"),
    ({}, [{"t_s": 1.0, "type": "gps_loss"}], r"type = 'gps_loss': expected one of inertia, torque, motor_fault, gyro_bias"),
])
def test_bad_sensor_keys_and_events_are_rejected_naming_file_and_key(sensors, events, match):
    with pytest.raises(ScenarioError, match=match):
        parse({"sensors": sensors, "events": events}, "bad.toml")


def test_every_sensor_key_and_event_is_documented_with_its_default():
    doc = (ROOT / "docs" / "running.md").read_text()
    for k in sensors_mod.KEYS:
        assert f"`{k.name}`" in doc, k.name
    for table, keys in sensors_mod.TABLES.items():
        assert f"[sensors.{table}]" in doc
        defaults = getattr(sensors_mod, table).REALISTIC
        for k in keys:
            row = next((line for line in doc.splitlines() if line.startswith(f"| `{k.name}`")), None)
            assert row is not None, k.name
            default = getattr(defaults, k.name)
            shown = "[" + ", ".join(f"{c:g}" for c in default) + "]" if isinstance(default, tuple) else f"{default:g}"
            assert shown.replace(" ", "") in row.replace(" ", ""), (k.name, shown, row)
    for kind, keys in sensors_mod.EVENT_KEYS.items():
        assert f'type = "{kind}"' in doc, kind
        for k in keys:
            assert f"`{k.name}`" in doc or f"{k.name} =" in doc, (kind, k.name)


# --- with the firmware ---------------------------------------------------------------------------------

def short_scenario(tmp_path: Path, name: str, sensors_toml: str, seconds: float = 1.5) -> Path:
    text = (SCENARIOS / "fig4.toml").read_text()
    data = tomllib.loads(text)
    assert "sensors" not in data and "duration_s" in data["scenario"]
    body = text.replace(f"duration_s = {data['scenario']['duration_s']}", f"duration_s = {seconds}")
    assert body != text
    p = tmp_path / f"{name}.toml"
    p.write_text(body + "\n" + sensors_toml)
    return p


def test_the_firmware_flies_byte_identically_with_realistic_or_ideal_sensors(tmp_path):
    """It controls on HIL_STATE_QUATERNION and ignores HIL_SENSOR and HIL_GPS (unknown messages are harmless)."""
    logs = []
    for name, toml in (("realistic", ""), ("ideal", '[sensors]\nmodel = "ideal"\n'),
                       ("other", "[sensors.gps]\nrate_hz = 5.0\n[sensors.imu]\naccel_range_m_s2 = 20.0\n")):
        log = tmp_path / f"{name}.tlog"
        fly_inprocess(short_scenario(tmp_path, name, toml), str(log), progress_s=1000)
        logs.append(log.read_bytes())
    assert len(logs[0]) > 10_000 and logs[0] == logs[1] == logs[2]


def test_sensor_fault_events_reach_the_firmware_log_at_their_time(tmp_path):
    toml = "".join(f'\n[[events]]\nt_s = {t}\ntype = "{kind}"\n{extra}\n' for t, kind, extra in (
        (0.3, "gyro_bias_step", "bias_rad_s = [0.02, 0.0, 0.0]"), (0.5, "accel_clipping", "range_m_s2 = 20.0"),
        (0.7, "baro_fault", 'fault = "freeze"'), (0.9, "gps_fault", 'fault = "lost"'),
        (1.1, "gps_fault", 'fault = "none"'), (1.3, "mag_disturbance", "field_gauss = [0.1, 0.0, 0.0]")))
    log = tmp_path / "faults.tlog"
    fly_inprocess(short_scenario(tmp_path, "faults", toml), str(log), progress_s=1000)
    d = read_log(str(log))
    got = [(t, text) for t, text in d.events if text.startswith("plant event: ")]
    want = [(300_000, "gyro bias step 0.02 0 0"), (500_000, "accel range 20"), (700_000, "baro fault freeze"),
            (900_000, "gps fault lost"), (1_100_000, "gps fault none"), (1_200_000, "torque"),
            (1_300_000, "mag disturbance 0.1 0 0")]
    assert [(t, text[:len("plant event: ") + len(w)]) for (t, text), (_, w) in zip(got, want)] == \
        [(t, f"plant event: {w}") for t, w in want]
    assert list(d.time_us[[0, -1]]) == [0, 1_490_000] and len(d.t) == 150


def test_the_scenario_examples_of_the_docs_parse():
    blocks = re.findall(r"```toml\n(.*?)```", (ROOT / "docs" / "running.md").read_text(), re.S)
    assert len(blocks) >= 2
    for b in blocks:
        sc = parse(tomllib.loads(b), "docs/running.md")
        Simulator(sc).sample()


def test_a_touchdown_is_felt_by_the_accelerometer_as_the_velocity_the_ground_took():
    """Falling onto the ground at v: the sample after the step that stopped it reads the mean
    acceleration of that step, (0 - v_start) / dt up (a shock); before, free fall; after, -g at rest."""
    sc = scenario(IDEAL, initial={"position_m": [0.0, 0.0, -0.05], "velocity_m_s": [0.3, 0.0, 1.0]},
                  plant={"ground_z_m": 0.0})
    run = fly(sc, 12)
    hit = next(k for k, (_, _, x) in enumerate(run) if x[12] >= 0.0)      # the first sample on the ground
    v_start = run[hit - 1][2][0:3]                                         # NED velocity when that step began
    s = run[hit][0]["HIL_SENSOR"]
    g = sc.plant.gravity_m_s2
    # level: body = NED; specific force = a - g e3 with a = -v_start / dt (the ground's impulse)
    assert s.xacc == pytest.approx(-v_start[0] / PERIOD_S, rel=1e-5)
    assert s.zacc == pytest.approx(-v_start[2] / PERIOD_S - g, rel=1e-5)
    assert all(m["HIL_SENSOR"].zacc == pytest.approx(0.0, abs=1e-5) for m, _, _ in run[:hit])     # free fall
    assert all(m["HIL_SENSOR"].zacc == pytest.approx(-g, abs=1e-5) for m, _, _ in run[hit + 1:])   # at rest


def test_on_the_ground_the_gyro_measures_the_turn_the_step_gave_the_attitude():
    """Ground contact zeroes the state's rates, but a torque still turns the attitude within each
    step (the plant's ground model): the gyro reads each step's mean rate, so integrating it
    (scipy's rotations, one rotation vector per sample) gives the true attitude, as in the air."""
    from scipy.spatial.transform import Rotation
    sc = scenario(IDEAL, [{"t_s": 0.05, "type": "torque", "torque_nm": [0.02, -0.01, 0.005]}],
                  plant={"ground_z_m": 0.0})
    run = fly(sc, 60)
    def rot(x):
        return Rotation.from_quat([x[4], x[5], x[6], x[3]])
    assert all(x[7:10] == [0.0, 0.0, 0.0] for _, _, x in run)            # the state's rates: zeroed
    turned = rot(run[0][2]).inv() * rot(run[-1][2])
    assert turned.magnitude() > 0.005                                   # the attitude did turn (0.3 deg)
    integrated = Rotation.identity()
    for m, _, _ in run[1:]:
        s = m["HIL_SENSOR"]
        integrated = integrated * Rotation.from_rotvec(np.array([s.xgyro, s.ygyro, s.zgyro]) * PERIOD_S)
    assert (integrated.inv() * turned).magnitude() < 1e-5
