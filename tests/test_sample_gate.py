"""The firmware's time base and sample validation, and the onboard schedule (pure)."""
import math
from types import SimpleNamespace

import pytest

from fc_firmware.parameters.config import ScheduledAction
from fc_firmware.vehicle.autopilot import Autopilot
from fc_firmware.parameters.param_table import make_param_table
from fc_firmware.vehicle.sample_gate import MAX_SAMPLE_JUMP_US, Origin, TimeBase, SampleTime, to_sample
from simlink.geo import to_global
from fc_firmware.vehicle.schedule import Schedule, apply

T = 10_000


def test_new_samples_count_missed_periods_and_report_odd_spacing_once():
    c = TimeBase()
    assert c.check(0, T).verdict is SampleTime.NEW
    assert c.check(T, T) == (SampleTime.NEW, 0, False, False)
    assert c.check(4 * T, T) == (SampleTime.NEW, 2, False, False)           # two samples missed
    assert c.check(5 * T + 1, T) == (SampleTime.NEW, 0, True, False)        # spacing not a whole period: said once
    assert c.check(6 * T + 2, T).odd_spacing is False
    assert c.missed == 2 and c.last_us == 6 * T + 2


def test_repeated_out_of_order_and_implausible_times_do_not_move_the_clock():
    c = TimeBase()
    c.check(5 * T, T)
    assert c.check(5 * T, T).verdict is SampleTime.REPEATED
    assert c.check(3 * T, T).verdict is SampleTime.OUT_OF_ORDER
    assert c.check(5 * T + MAX_SAMPLE_JUMP_US + 1, T).verdict is SampleTime.IMPLAUSIBLE
    assert c.check(5 * T + MAX_SAMPLE_JUMP_US, T).verdict is SampleTime.NEW   # exactly the limit: adopted
    assert (c.repeated, c.out_of_order, c.implausible) == (1, 1, 1)
    c.reset()
    assert c.check(0, T).verdict is SampleTime.NEW                    # a new plant session starts over


def state(q, rates=(0.0, 0.0, 0.0), alt_mm=488_000, lat_e7=473977420, lon_e7=85455940, v_cm_s=(0, 0, 0)):
    return SimpleNamespace(time_usec=T, attitude_quaternion=list(q), rollspeed=rates[0], pitchspeed=rates[1],
                           yawspeed=rates[2], alt=alt_mm, lat=lat_e7, lon=lon_e7, vx=v_cm_s[0], vy=v_cm_s[1],
                           vz=v_cm_s[2])


ORIGIN = Origin(473977420, 85455940, 488_000)


def test_valid_samples_are_normalised_and_position_is_relative_to_the_origin():
    s = to_sample(state((1.05, 0.0, 0.0, 0.0), alt_mm=490_500, v_cm_s=(150, -20, 5)), ORIGIN)
    assert s.q == (1.0, 0.0, 0.0, 0.0) and s.z_m == pytest.approx(-2.5)
    assert s.velocity_ned_m_s == (1.5, -0.2, 0.05) and s.north_east_m == (0.0, 0.0)


def test_position_comes_back_from_the_plant_projection_to_the_wire_resolution():
    """The plant's HIL position (simlink.geo.to_global, degE7) read back: within 1.2 cm."""
    for north, east in ((20.0, 0.0), (-30.0, 12.5), (0.0, -1000.0)):
        p = to_global(ORIGIN.geo, north, east, 0.0)
        s = to_sample(state((1, 0, 0, 0), lat_e7=round(p.lat_deg * 1e7), lon_e7=round(p.lon_deg * 1e7)), ORIGIN)
        assert s.north_east_m == pytest.approx((north, east), abs=0.012)


@pytest.mark.parametrize("q, rates", [((math.nan, 0, 0, 0), (0, 0, 0)), ((1.0, 0, 0, 0), (0, math.inf, 0)),
                                      ((0.5, 0, 0, 0), (0, 0, 0)), ((1.2, 0, 0, 0), (0, 0, 0)),
                                      ((0, 0, 0, 0), (0, 0, 0))])
def test_unusable_samples_are_refused(q, rates):
    assert to_sample(state(q, rates), ORIGIN) is None


def test_schedule_gives_each_action_once_in_time_order_and_applies_it():
    ap = Autopilot(make_param_table())
    ap.plant_ok = True
    s = Schedule([ScheduledAction(2 * T, {}, "arm"), ScheduledAction(T, {"ATT_MODE": 1}, None),
                  ScheduledAction(3 * T, {}, "land")])
    assert s.due(0) == []
    first = s.due(T)
    assert [a.time_us for a in first] == [T]
    assert apply(first[0], ap, T) == ["schedule: ATT_MODE=1"] and ap.params["ATT_MODE"] == 1
    later = s.due(10 * T)
    assert [a.command for a in later] == ["arm", "land"] and s.due(20 * T) == []
    assert apply(later[0], ap, 10 * T) == [] and ap.fc.armed
    assert apply(later[1], ap, 10 * T) == ["schedule: land refused: AUTO.LAND: already landed"]
