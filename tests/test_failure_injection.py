"""Failure injection (MAV_CMD_INJECT_FAILURE, SYS_FAILURE_EN): the answers, the plant's fault models
the injection reaches (compared with the same fault as a scenario event), the thrust of a weak or
failed motor in closed form, what the firmware's estimator then receives, the IMU streams that show
it, and the same flight in both engines."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from conftest import judge_shipped, run_sitl
from gcs_tools.engine import InProcessFlight, fly_inprocess
from gcs_tools.logread import read_log
from fc_firmware.estimation.inputs import Reject
from fc_firmware.mavlink import imu_messages
from simlink import failures
from simlink.wire import through_wire
from sitl_plant.model import Q0, Q3, VZ, WX, WZ, derivative, virtual_inputs
from sitl_plant.scenario import parse
from sitl_plant.simulator import Simulator
from test_gcs_protocol import acks, command, protocol

GYRO, ACCEL, MAG, BARO, GPS = (M.FAILURE_UNIT_SENSOR_GYRO, M.FAILURE_UNIT_SENSOR_ACCEL, M.FAILURE_UNIT_SENSOR_MAG,
                               M.FAILURE_UNIT_SENSOR_BARO, M.FAILURE_UNIT_SENSOR_GPS)
MOTOR, BATTERY = M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_UNIT_SYSTEM_BATTERY
OK, OFF, STUCK, GARBAGE, WRONG = (M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_STUCK,
                                  M.FAILURE_TYPE_GARBAGE, M.FAILURE_TYPE_WRONG)
INJECT = M.MAV_CMD_INJECT_FAILURE


# -- the answers (PX4: DENIED unless SYS_FAILURE_EN, UNSUPPORTED what the simulation does not model)
def test_injection_is_denied_unless_sys_failure_en_is_1():
    g = protocol()
    assert g.ap.params.integer("SYS_FAILURE_EN") == 0
    assert acks(command(g, INJECT, GPS, OFF, 0)) == [M.MAV_RESULT_DENIED]
    assert g.ap.injections == []
    g.ap.params.set("SYS_FAILURE_EN", 1)
    assert acks(command(g, INJECT, GPS, OFF, 0)) == [M.MAV_RESULT_ACCEPTED]
    assert g.ap.injections == [failures.Injection(GPS, OFF, 0)]


@pytest.mark.parametrize("unit, kind, instance, result", [
    (GYRO, STUCK, 0, M.MAV_RESULT_ACCEPTED), (ACCEL, OFF, 1, M.MAV_RESULT_ACCEPTED),
    (MAG, OK, 0, M.MAV_RESULT_ACCEPTED), (BARO, STUCK, 0, M.MAV_RESULT_ACCEPTED),
    (GPS, WRONG, 0, M.MAV_RESULT_ACCEPTED), (MOTOR, OFF, 4, M.MAV_RESULT_ACCEPTED), (MOTOR, OK, 0, M.MAV_RESULT_ACCEPTED),
    (GPS, GARBAGE, 0, M.MAV_RESULT_UNSUPPORTED), (GYRO, WRONG, 0, M.MAV_RESULT_UNSUPPORTED),
    (MOTOR, STUCK, 1, M.MAV_RESULT_UNSUPPORTED), (BATTERY, STUCK, 0, M.MAV_RESULT_UNSUPPORTED),
    (BATTERY, OFF, 1, M.MAV_RESULT_DENIED),
    (M.FAILURE_UNIT_SENSOR_AIRSPEED, OFF, 0, M.MAV_RESULT_UNSUPPORTED), (77, OFF, 0, M.MAV_RESULT_UNSUPPORTED),
    (GPS, 42, 0, M.MAV_RESULT_UNSUPPORTED),
    (MOTOR, OFF, 5, M.MAV_RESULT_DENIED), (GYRO, OFF, 2, M.MAV_RESULT_DENIED),
])
def test_the_answer_to_each_unit_and_type(unit, kind, instance, result):
    g = protocol(SYS_FAILURE_EN=1)
    assert acks(command(g, INJECT, unit, kind, instance)) == [result]
    assert g.ap.injections == ([failures.Injection(unit, kind, instance)] if result == M.MAV_RESULT_ACCEPTED else [])


def test_battery_off_makes_the_battery_simulator_read_empty_until_ok():
    """As PX4's battery simulator: not the plant's (the simulated pack runs beside the firmware)."""
    g = protocol(SYS_FAILURE_EN=1)
    full = g.ap.battery.draw(1.0, 50.0)
    assert acks(command(g, INJECT, BATTERY, OFF, 0)) == [M.MAV_RESULT_ACCEPTED]
    assert g.ap.injections == []                             # nothing for the plant
    empty = g.ap.battery.draw(1.0, 50.0)
    assert empty.remaining == 0.0 and empty.warning == 3 and empty.voltage_v < full.voltage_v
    assert any(n.text == "failure injected: battery off" for n in g.ap.commander.take_notices())
    assert acks(command(g, INJECT, BATTERY, OK, 0)) == [M.MAV_RESULT_ACCEPTED]
    again = g.ap.battery.draw(1.0, 50.0)
    assert full.remaining - 3e-3 < again.remaining < full.remaining and again.warning == 0    # its own charge again


def test_non_finite_params_are_denied():
    g = protocol(SYS_FAILURE_EN=1)
    assert acks(command(g, INJECT, math.nan, OFF, 0)) == [M.MAV_RESULT_DENIED]
    assert g.ap.injections == []


# -- the plant: an injection is the plant's own fault model ---------------------------------------
def sim_of(events=(), sensors=None, plant=None, initial=None):
    return Simulator(parse({"scenario": {"seed": 4, "duration_s": 5.0}, "sensors": sensors or {},
                            "events": list(events), "plant": plant or {}, "initial": initial or {}}, "<test>"))


def inject(unit, kind, instance=0):
    """The COMMAND_LONG the firmware sends the plant, as the plant decodes it."""
    return through_wire(failures.to_plant(failures.Injection(unit, kind, instance)))


def run(sim, n, at=None, msg=None):
    """n samples with the motors off; ``msg`` handed to the plant after sample ``at`` (as the
    firmware sends it before its answer). Per sample: the decoded messages by type, the event texts."""
    out = []
    for k in range(n):
        s = sim.sample()
        out.append(({m.get_type(): through_wire(m) for m in s.messages}, [through_wire(t).text for t in s.texts]))
        if k == at:
            assert sim.inject(msg)
        sim.step()
    return out


def sensor_rows(samples):
    return [tuple(getattr(m["HIL_SENSOR"], f) for f in m["HIL_SENSOR"].get_fieldnames()[1:]) for m, _ in samples]


@pytest.mark.parametrize("unit, kind, event", [
    (BARO, STUCK, {"type": "baro_fault", "fault": "freeze"}),
    (BARO, OFF, {"type": "baro_fault", "fault": "off"}),
    (GYRO, STUCK, {"type": "gyro_fault", "fault": "stuck"}),
    (ACCEL, OFF, {"type": "accel_fault", "fault": "off"}),
    (MAG, STUCK, {"type": "mag_fault", "fault": "stuck"}),
])
def test_a_sensor_injection_gives_what_the_plants_fault_event_gives(unit, kind, event):
    """Injected after sample 20, the sensor output from sample 21 on is the one of the same fault as a
    scenario event at sample 21, value for value, noise included (one set of fault models)."""
    initial = {"rate_rad_s": [0.3, -0.2, 0.1]}          # tumbling in free fall: every reading changes
    injected = run(sim_of(initial=initial), 40, at=20, msg=inject(unit, kind))
    scheduled = run(sim_of([{"t_s": 0.21, **event}], initial=initial), 40)
    normal = run(sim_of(initial=initial), 40)
    assert sensor_rows(injected) == sensor_rows(scheduled)
    assert sensor_rows(injected)[:21] == sensor_rows(normal)[:21]
    assert sensor_rows(injected)[21:] != sensor_rows(normal)[21:]
    assert "(injected)" in "".join(injected[21][1])
    assert not any("(injected)" in "".join(t) for _, t in injected[:21])


def test_stuck_repeats_and_off_clears_the_fields_updated_bits():
    stuck = run(sim_of(initial={"rate_rad_s": [0.3, -0.2, 0.1]}), 30, at=10, msg=inject(GYRO, STUCK))
    gyro = [(m["HIL_SENSOR"].xgyro, m["HIL_SENSOR"].ygyro, m["HIL_SENSOR"].zgyro) for m, _ in stuck]
    assert len(set(gyro[11:])) == 1 and gyro[11] == gyro[10] and len(set(gyro[:11])) == 11
    off = run(sim_of(), 30, at=10, msg=inject(BARO, OFF))
    flags = [m["HIL_SENSOR"].fields_updated for m, _ in off]
    assert flags[:11] == [0x1FFF] * 11
    assert flags[11:] == [0x1FFF & ~(0b1111 << 9)] * 19
    ok_again = sim_of()
    run(ok_again, 5, at=2, msg=inject(BARO, OFF))
    run(ok_again, 3, at=0, msg=inject(BARO, OK))
    assert run(ok_again, 1)[0][0]["HIL_SENSOR"].fields_updated == 0x1FFF


def gps_fixes(samples):
    return [(m["HIL_GPS"].lat, m["HIL_GPS"].lon, m["HIL_GPS"].alt, m["HIL_GPS"].vn) if "HIL_GPS" in m else None
            for m, _ in samples]


def test_gps_off_is_the_lost_gps_and_wrong_is_pxs_offset():
    moving = {"velocity_m_s": [3.0, 1.0, 0.0]}
    off = gps_fixes(run(sim_of(initial=moving), 100, at=49, msg=inject(GPS, OFF)))
    lost = gps_fixes(run(sim_of([{"t_s": 0.5, "type": "gps_fault", "fault": "lost"}], initial=moving), 100))
    assert off == lost and all(f is None for f in off[50:]) and sum(f is not None for f in off[:50]) == 5
    ideal = {"model": "ideal"}
    wrong = gps_fixes(run(sim_of(sensors=ideal, initial=moving), 100, at=49, msg=inject(GPS, WRONG)))
    right = gps_fixes(run(sim_of(sensors=ideal, initial=moving), 100))
    assert wrong[:50] == right[:50]
    for w, r in zip(wrong[50:], right[50:]):
        if r is not None:
            assert w[0] - r[0] == pytest.approx(1e7, abs=1)          # +1 deg latitude [degE7]
            assert w[1] - r[1] == pytest.approx(1e7, abs=1)          # +1 deg longitude
            assert w[2] - r[2] == pytest.approx(100_000, abs=1)      # +100 m [mm]
            assert w[3] - r[3] == 500                                # +5 m/s north [cm/s]
    stuck = gps_fixes(run(sim_of(initial=moving), 100, at=49, msg=inject(GPS, STUCK)))
    sent = [f for f in stuck[50:] if f is not None]
    assert len(sent) == 5 and len(set(sent)) == 1 and sent[0] == [f for f in stuck[:50] if f is not None][-1]


def test_the_plant_ignores_an_injection_it_has_no_model_for():
    sim = sim_of()
    before = list(sim.vehicle.thrust_scale)
    assert sim.inject(inject(MOTOR, STUCK, 1)) and sim.injections_refused == 1
    assert sim.inject(through_wire(M.MAVLink_command_long_message(0, 51, INJECT, 0, math.nan, 1, 0, 0, 0, 0, 0)))
    assert sim.injections_refused == 2 and sim.vehicle.thrust_scale == before and sim.sample().events == ()
    assert not sim.inject(through_wire(M.MAVLink_command_long_message(0, 51, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)))


# -- motors: the thrust the plant applies, in closed form ---------------------------------------
OMEGA = 400.0


def accelerations(sim):
    """The total thrust's vertical acceleration [m/s^2 up] and the body angular accelerations [rad/s^2]
    after one period with every rotor commanded to OMEGA (no motor lag; level, at rest at the start)."""
    sim.check.controls, sim.check.armed = (OMEGA / sim.vehicle.params.omega_max_rad_s,) * 4, True
    sim.step()
    x, xd = sim.vehicle.x, sim.vehicle.xdot
    q0, q1, q2, q3 = x[Q0:Q3 + 1]
    tilt = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3          # R33: the body z axis's vertical component
    return (sim.vehicle.params.gravity_m_s2 - xd[VZ]) / tilt, xd[WX:WZ + 1]


def test_a_motor_at_70_percent_and_an_injected_motor_off_in_closed_form():
    plant = {"motor_tau_s": 0.0}
    healthy = sim_of(plant=plant)
    p = healthy.vehicle.params
    b, m, L, jy = p.thrust_b_ns2, p.mass_kg, p.arm_length_m, p.jy_kg_m2
    az, _ = accelerations(healthy)
    assert az == pytest.approx(4 * b * OMEGA ** 2 / m, rel=1e-9)
    weak = sim_of([{"t_s": 0.0, "type": "motor_fault", "motor": 1, "thrust_scale": 0.7}], plant=plant)
    weak.sample()
    az, (dp, dq, _) = accelerations(weak)
    assert az == pytest.approx(3.7 * b * OMEGA ** 2 / m, rel=1e-9)       # 70 % of one rotor's thrust
    assert abs(dq) == pytest.approx(L * 0.3 * b * OMEGA ** 2 / jy, rel=1e-3)  # front rotor weak: pitch torque
    assert abs(dp) < 0.02 * abs(dq)                    # no roll torque (only the couplings of the rates it made)
    at_rest = derivative(sim_of(plant=plant).vehicle.x, virtual_inputs([OMEGA] * 4, p, weak.vehicle.thrust_scale), p)
    assert at_rest[VZ] == pytest.approx(p.gravity_m_s2 - 3.7 * b * OMEGA ** 2 / m, rel=1e-12)
    assert abs(at_rest[WX + 1]) == pytest.approx(L * 0.3 * b * OMEGA ** 2 / jy, rel=1e-12) and at_rest[WX] == 0.0
    failed = sim_of(plant=plant)
    failed.sample()
    assert failed.inject(inject(MOTOR, OFF, 3))
    az, (_, dq3, _) = accelerations(failed)
    assert failed.vehicle.thrust_scale == [1.0, 1.0, 0.0, 1.0]
    assert az == pytest.approx(3 * b * OMEGA ** 2 / m, rel=1e-9)
    assert abs(dq3) == pytest.approx(L * b * OMEGA ** 2 / jy, rel=1e-3) and dq3 * dq < 0   # the rear one: the other way
    assert failed.inject(inject(MOTOR, OK, 0)) and failed.vehicle.thrust_scale == [1.0] * 4
    every = sim_of(plant=plant)
    every.inject(inject(MOTOR, OFF, 0))
    assert accelerations(every)[0] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("name", ["motor70", "motor70_fixed"])
def test_the_weak_motor_scenarios_meet_their_expectations(flown, name):
    judge_shipped(name, flown(name))


def test_the_weak_motor_makes_miac_chatter_where_the_fixed_law_is_calm(flown):
    """MIAC takes the missing torque for inertia: Ĵy grows several-fold and with that gain the front
    and rear rotors chatter in hover; the fixed law's rotors hold steady speeds (docs/figures.md)."""
    spread = {}
    for name in ("motor70", "motor70_fixed"):
        d = read_log(flown(name))
        hover = (d.t >= 3.0) & (d.t < 6.0)
        spread[name] = [float(d[f"omega{i}_rad_s"][hover].std()) for i in (1, 3)]
        assert max(float(d[f"omega{i}_rad_s"][hover].std()) for i in (2, 4)) < 10.0    # the side rotors: steady
    assert min(spread["motor70"]) > 20.0 and max(spread["motor70_fixed"]) < 5.0


# -- the firmware: what its estimator receives ---------------------------------------------------
EST_HOVER = """[scenario]
duration_s = {duration}
seed = 2
[plant]
ground_z_m = 0.0
[sensors.imu]
gyro_turn_on_bias_sigma_rad_s = 0.0
accel_turn_on_bias_sigma_m_s2 = 0.0
[firmware.params]
EST_SOURCE = 1
EKF2_GPS_DELAY = 120
SYS_FAILURE_EN = {enabled}
[[firmware.schedule]]
t_s = 1.0
command = "arm"
[[firmware.schedule]]
t_s = 2.0
command = "takeoff"
[[firmware.schedule]]
t_s = 5.0
command = "inject_failure"
unit = "{unit}"
failure = "{failure}"
"""


def flight(tmp_path, unit, failure, enabled=1, duration=12.0):
    path = tmp_path / f"{unit}_{failure}_{enabled}.toml"
    path.write_text(EST_HOVER.format(duration=duration, enabled=enabled, unit=unit, failure=failure))
    return InProcessFlight(path, str(tmp_path / f"{unit}_{failure}_{enabled}.tlog"), progress_s=1e9)


def fly_to(f, t_s):
    """Fly the in-process flight ``f`` on to simulation time ``t_s``."""
    while f.sim.time_us < round(t_s * 1e6):
        f.command(f.firmware(f.sample()))
        f.step()
    return f


def flight_to(tmp_path, t_s, unit, failure, enabled=1):
    return fly_to(flight(tmp_path, unit, failure, enabled), t_s)


def test_an_injected_gyro_stuck_is_what_the_estimator_receives_and_refuses(tmp_path):
    f = fly_to(flight(tmp_path, "gyro", "stuck"), 4.9)
    si = f.fw.state_input
    before = si.sensor.gyro_rad_s
    fly_to(f, 5.1)
    stuck = si.sensor.gyro_rad_s
    assert stuck != before and f.sim.sensors.imu.gyro.fault == "stuck"
    fly_to(f, 6.0)
    assert si.sensor.gyro_rad_s == stuck                 # the estimator's input: frozen
    assert si.estimator.sensor_check.rejected["gyro"].get(Reject.STALE, 0) > 50      # ~0.9 s of frozen readings
    assert f.fw.ap.injections == []                      # forwarded, nothing left in the firmware
    f.fw.close()
    calm = flight_to(tmp_path, 6.0, "gyro", "stuck", enabled=0)
    assert calm.fw.state_input.estimator.sensor_check.rejected["gyro"].get(Reject.STALE, 0) == 0
    assert calm.sim.sensors.imu.gyro.fault == "none"     # SYS_FAILURE_EN 0: it never reached the plant
    calm.fw.close()


def test_an_injected_baro_off_and_gps_off_starve_the_estimator_of_them(tmp_path):
    f = flight_to(tmp_path, 6.0, "baro", "off")
    est = f.fw.state_input.estimator
    assert est.sensor_check.rejected["baro"].get(Reject.NOT_UPDATED, 0) == pytest.approx(100, abs=2)
    assert est.last_accepted.baro_us <= 5_010_000 < f.sim.time_us - 900_000
    f.fw.close()
    g = flight_to(tmp_path, 11.0, "gps", "off")
    est = g.fw.state_input.estimator
    assert 4_800_000 <= est.last_accepted.gps_us <= 5_010_000
    assert est.timeouts(g.sim.time_us - 10_000).gps                      # EKF2's GPS timeout: lost
    g.fw.close()


def test_the_imu_streams_show_the_estimators_input(tmp_path):
    f = flight_to(tmp_path, 6.0, "gyro", "stuck")
    g = f.fw.gcs
    s = f.fw.state_input.sensor
    hr = g.message_by_id(M.MAVLINK_MSG_ID_HIGHRES_IMU)
    assert (hr.time_usec, hr.xgyro, hr.ygyro, hr.zgyro, hr.zacc) == (s.time_us, *s.gyro_rad_s, s.accel_z_m_s2)
    assert hr.abs_pressure == s.abs_pressure_hpa and hr.fields_updated == 0x1FFF
    scaled = g.message_by_id(M.MAVLINK_MSG_ID_SCALED_IMU)
    assert scaled.zacc == round(s.accel_z_m_s2 * 1000 / 9.80665) and scaled.xgyro == round(s.gyro_x_rad_s * 1000)
    assert scaled.time_boot_ms == s.time_us // 1000 and -1100 < scaled.zacc < -900          # hovering: about -1 g
    raw = g.message_by_id(M.MAVLINK_MSG_ID_RAW_IMU)
    assert (raw.xacc, raw.zgyro, raw.xmag) == (scaled.xacc, scaled.zgyro, scaled.xmag)
    sp = g.message_by_id(M.MAVLINK_MSG_ID_SCALED_PRESSURE)
    assert sp.press_abs == s.abs_pressure_hpa and sp.temperature == round(s.temperature_c * 100)
    f.fw.close()
    off = flight_to(tmp_path, 6.0, "accel", "off")
    hr = off.fw.gcs.message_by_id(M.MAVLINK_MSG_ID_HIGHRES_IMU)
    assert hr.fields_updated == 0x1FFF & ~0b111                          # the accelerometer delivers nothing
    off.fw.close()


def test_imu_streams_are_off_until_a_rate_is_set_then_streamed():
    g = protocol()
    for mid in imu_messages.BUILDERS:
        assert g.streams.interval(mid) == -1
        replies = command(g, M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 20_000)
        assert acks(replies) == [M.MAV_RESULT_ACCEPTED]
        assert g.streams.interval(mid) == 20_000
    assert g.message_by_id(M.MAVLINK_MSG_ID_HIGHRES_IMU) is None             # no HIL_SENSOR read yet
    assert acks(command(g, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HIGHRES_IMU, 0)) == [M.MAV_RESULT_ACCEPTED]
    assert g.streams.interval(M.MAVLINK_MSG_ID_HIGHRES_IMU) == -1             # 0: back to the default (off)


# -- both engines, the same flight ------------------------------------------------------------
def test_an_injection_flies_the_same_in_both_engines(tmp_path):
    path = tmp_path / "mag.toml"
    path.write_text(EST_HOVER.format(duration=7.0, enabled=1, unit="motor", failure="off").replace(
        'unit = "motor"\nfailure = "off"', 'unit = "mag"\nfailure = "stuck"'))
    two = tmp_path / "two.tlog"
    proc = run_sitl(path, two)
    assert proc.returncode == 0, proc.stderr[-2000:]
    one = tmp_path / "one.tlog"
    fly_inprocess(path, str(one), progress_s=1e9)
    assert one.read_bytes() == two.read_bytes()
    assert b"mag fault stuck (injected)" in one.read_bytes()
