"""Land detector: touchdown, hover, disarm, take-off and glitches on synthetic simulation time (pure)."""
import math
import random

import pytest

from fc_firmware.land_detector.land_detector import LOW_THRUST_HOVER_KNOWN, PARAMS, LandDetector, LandInput
from fc_firmware.parameters.params import ParamTable

S = 1_000_000     # us
STEP_US = 10_000  # the firmware's 100 Hz iteration

# in the air under the position controller (LAND, HOLD, ...): its thrust, its commanded motion
HOVER = LandInput(armed=True, vertical_speed_m_s=0.0, horizontal_speed_m_s=0.0, thrust_ratio=1.0,
                  descending=False, climbing=False, climb_rate_control=True)
# armed on the ground, the rotors idling (no position control)
ON_GROUND = HOVER._replace(thrust_ratio=0.0, climb_rate_control=False)
TOUCHDOWN_THRUST = 0.2      # the autopilot's thrust once a descent has ground contact
LAND_SPEEDS_M_S = [0.2, 0.3, 0.49]      # MPC_LAND_SPEED's range below LNDMC_Z_VEL_MAX (0.5): "still"


def detector(landed: bool = False, **params) -> LandDetector:
    p = ParamTable([PARAMS])
    p.update(params)
    d = LandDetector(p)
    d.reset(landed=landed)
    return d


def run(d: LandDetector, start_us: int, end_us: int, inp) -> list[tuple[int, bool]]:
    """Update every STEP_US in [start_us, end_us); ``inp`` is a LandInput or a function of the time."""
    return [(t, d.update(t, inp(t) if callable(inp) else inp)) for t in range(start_us, end_us, STEP_US)]


def first_landed_us(history: list[tuple[int, bool]]) -> int | None:
    return next((t for t, landed in history if landed), None)


def test_parameters_are_px4s_with_the_documented_defaults():
    p = ParamTable([PARAMS])
    assert (p["LNDMC_Z_VEL_MAX"], p["LNDMC_XY_VEL_MAX"], p["LNDMC_TRIG_TIME"], p["LNDMC_LOW_T_THR"]) \
        == (0.5, 1.5, 0.9, 0.3)


@pytest.mark.parametrize("trig_time_s", [0.9, 0.3, 1.5])
def test_touchdown_is_landed_after_the_three_stages(trig_time_s):
    """Descend at 0.5 m/s in LAND, touch down at 2 s (speed 0), thrust ramps from 0.9 x hover to idle in 0.2 s:
    ground contact needs low thrust (< 0.6 under the position controller), maybe landed minimal thrust (< 0.3)."""
    touchdown_us = 2 * S

    def landing(t: int) -> LandInput:
        if t < touchdown_us:
            return HOVER._replace(vertical_speed_m_s=0.5, thrust_ratio=0.9, descending=True)
        ramp = min(1.0, (t - touchdown_us) / (0.2 * S))
        return HOVER._replace(thrust_ratio=0.9 * (1.0 - ramp), descending=True)

    d = detector(LNDMC_TRIG_TIME=trig_time_s)
    history = run(d, 0, 5 * S, landing)
    stage_us = trig_time_s / 3 * S
    low_us = touchdown_us + 0.2 * S * (1 - LOW_THRUST_HOVER_KNOWN / 0.9)       # stage 1 starts
    minimal_us = touchdown_us + 0.2 * S * (1 - 0.3 / 0.9)                      # stage 2's condition
    expected_us = max(low_us + stage_us, minimal_us) + 2 * stage_us
    landed_at = first_landed_us(history)
    assert landed_at is not None and abs(landed_at - expected_us) <= 2 * STEP_US
    assert all(landed for t, landed in history if t >= landed_at)             # and stays landed
    assert d.ground_contact and d.maybe_landed and d.landed


@pytest.mark.parametrize("trig_time_s", [0.9, 0.3, 1.5])
@pytest.mark.parametrize("land_speed_m_s", LAND_SPEEDS_M_S)
def test_real_touchdown_in_closed_loop_is_landed_within_the_trigger_time(trig_time_s, land_speed_m_s):
    """Descending at land speed, the ground stops the vehicle at 2 s; the velocity loop unwinds the
    thrust from hover at 0.5 x hover per s; at ground contact the autopilot drops it to the
    touchdown thrust (as Autopilot.step). Landed LNDMC_TRIG_TIME after the thrust first fell below
    the low-thrust level, on the 10 ms grid."""
    touchdown_us = 2 * S
    d = detector(LNDMC_TRIG_TIME=trig_time_s)
    history = []
    for t in range(0, 8 * S, STEP_US):
        if t < touchdown_us:
            inp = HOVER._replace(vertical_speed_m_s=land_speed_m_s, descending=True)
        else:
            unwound = max(0.0, 1.0 - 0.5 * (t - touchdown_us) / S)
            inp = HOVER._replace(thrust_ratio=TOUCHDOWN_THRUST if d.ground_contact else unwound, descending=True)
        history.append((t, d.update(t, inp)))
    low_us = touchdown_us + (1.0 - LOW_THRUST_HOVER_KNOWN) / 0.5 * S
    landed_at = first_landed_us(history)
    assert landed_at is not None and low_us <= landed_at <= low_us + trig_time_s * S + 3 * STEP_US
    assert not any(landed for t, landed in history if t < touchdown_us)


def test_stages_are_confirmed_in_order():
    d = detector()
    seen = []
    for t in range(0, 2 * S, STEP_US):
        d.update(t, ON_GROUND)
        seen.append((t, d.ground_contact, d.maybe_landed, d.landed))
    first = [next(t for t, *states in seen if states[i]) for i in range(3)]
    assert first == [300_000, 600_000, 900_000]


@pytest.mark.parametrize("position_control", [True, False])
def test_hovering_for_a_minute_is_never_ground_contact(position_control):
    d = detector()
    hover = HOVER._replace(climb_rate_control=position_control)
    for t in range(0, 60 * S, STEP_US):
        d.update(t, hover)
        assert not d.ground_contact and not d.maybe_landed and not d.landed


def test_hovering_with_a_commanded_descent_blocked_is_never_ground_contact():
    """LAND commanded but the vehicle holds still at hover thrust (e.g. the descent just started, or a
    ledge it cannot see): still and descending is not ground contact, the thrust is not low."""
    d = detector()
    for t in range(0, 60 * S, STEP_US):
        d.update(t, HOVER._replace(descending=True))
        assert not d.ground_contact and not d.maybe_landed and not d.landed


@pytest.mark.parametrize("land_speed_m_s", LAND_SPEEDS_M_S)
def test_descending_at_land_speed_is_never_ground_contact(land_speed_m_s):
    """The descent of LAND below LNDMC_Z_VEL_MAX, thrust about hover with noise, for a minute."""
    rng = random.Random(2)
    d = detector()
    for t in range(0, 60 * S, STEP_US):
        d.update(t, HOVER._replace(vertical_speed_m_s=land_speed_m_s + rng.gauss(0.0, 0.05),
                                   thrust_ratio=1.0 + rng.gauss(0.0, 0.05), descending=True))
        assert not d.ground_contact and not d.maybe_landed and not d.landed


def test_noisy_vertical_speed_while_hovering_is_never_landed():
    rng = random.Random(1)
    d = detector()

    def noisy(t: int) -> LandInput:
        return HOVER._replace(vertical_speed_m_s=rng.gauss(0.0, 0.05), horizontal_speed_m_s=abs(rng.gauss(0.0, 0.1)),
                              thrust_ratio=1.0 + rng.gauss(0.0, 0.05))
    assert first_landed_us(run(d, 0, 60 * S, noisy)) is None


def test_disarm_is_landed_at_once():
    d = detector()
    run(d, 0, S, HOVER)
    assert not d.landed
    assert d.update(S, HOVER._replace(armed=False, thrust_ratio=0.0))
    assert d.landed and d.maybe_landed and d.ground_contact


def test_disarmed_even_while_moving_is_landed():
    d = detector()
    assert d.update(0, HOVER._replace(armed=False, vertical_speed_m_s=3.0, thrust_ratio=0.0))


def test_armed_on_the_ground_at_idle_stays_landed():
    d = detector(landed=True)
    assert all(landed for _, landed in run(d, 0, 10 * S, ON_GROUND))


@pytest.mark.parametrize("takeoff", [
    ON_GROUND._replace(thrust_ratio=0.5, climbing=True),          # thrust up, climb commanded
    ON_GROUND._replace(vertical_speed_m_s=-0.6),                   # moving up beyond LNDMC_Z_VEL_MAX
    ON_GROUND._replace(thrust_ratio=1.2, climbing=True, vertical_speed_m_s=-0.1),
])
def test_take_off_is_not_landed_at_once(takeoff):
    d = detector(landed=True)
    run(d, 0, S, ON_GROUND)
    assert d.landed
    assert not d.update(S, takeoff)
    assert not d.ground_contact and not d.maybe_landed


def test_climbing_at_low_thrust_is_not_ground_contact():
    """Take-off spool-up: the climb is commanded before the thrust passes the low threshold."""
    d = detector(landed=False)
    history = run(d, 0, 5 * S, ON_GROUND._replace(thrust_ratio=0.1, climbing=True))
    assert first_landed_us(history) is None and not d.ground_contact


def test_brief_ground_contact_shorter_than_the_stages_is_not_landed():
    """A bounce: low thrust and still for 0.8 s (< 0.9 s), then hover again; repeated."""
    d = detector()

    def bounce(t: int) -> LandInput:
        return ON_GROUND if t % (2 * S) < 800_000 else HOVER
    history = run(d, 0, 20 * S, bounce)
    assert first_landed_us(history) is None


def test_a_break_in_the_conditions_restarts_the_stage_time():
    d = detector()
    run(d, 0, 800_000, ON_GROUND)                          # 0.8 s: maybe landed, not yet landed
    assert d.maybe_landed and not d.landed
    d.update(800_000, ON_GROUND._replace(horizontal_speed_m_s=2.0))   # one sample sliding sideways
    assert not d.ground_contact and not d.maybe_landed
    history = run(d, 810_000, 3 * S, ON_GROUND)
    assert first_landed_us(history) == 810_000 + 900_000


@pytest.mark.parametrize("inp", [ON_GROUND, HOVER._replace(thrust_ratio=0.0, descending=True),
                                 HOVER._replace(thrust_ratio=TOUCHDOWN_THRUST)])
def test_free_fall_is_never_landed(inp):
    """Thrust at idle in the air: vertical speed g t leaves the window after 51 ms, inside stage 1."""
    d = detector()
    for t in range(0, 3 * S, STEP_US):
        d.update(t, inp._replace(vertical_speed_m_s=9.81 * t / S))
        assert not d.ground_contact and not d.landed


def test_a_scenario_starting_in_flight_is_not_landed():
    d = detector(landed=False)
    assert not d.landed and not d.update(0, HOVER)


@pytest.mark.parametrize("field", ["vertical_speed_m_s", "horizontal_speed_m_s", "thrust_ratio"])
def test_non_finite_inputs_are_not_landed(field):
    d = detector(landed=True)
    run(d, 0, S, ON_GROUND)
    assert not d.update(S, ON_GROUND._replace(**{field: math.nan}))
    history = run(d, S + STEP_US, 3 * S, ON_GROUND._replace(**{field: math.inf}))
    assert first_landed_us(history) is None


def test_time_going_back_restarts_the_stage_time():
    d = detector()
    run(d, 5 * S, 5 * S + 200_000, ON_GROUND)
    history = run(d, 0, 2 * S, ON_GROUND)                  # simulation time reset
    assert first_landed_us(history) == 900_000
