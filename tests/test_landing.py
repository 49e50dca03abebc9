"""LAND and RTL's landing in closed loop (lockstep, in process): no thrust cut in the air, no thrust
step at the descent's start, touchdown detected and disarmed within a bound derived from the
parameters. The flights take off to 8 m over flat ground, hold, then land (or return)."""
import numpy as np
import pytest

from fc_firmware.land_detector.land_detector import LOW_THRUST_HOVER_KNOWN
from fc_firmware.parameters.param_table import make_param_table
from gcs_tools.engine import fly_to_memory

from conftest import SCENARIOS

P = make_param_table()
HOVER_N = P["VEH_MASS"] * 9.81
LAND_AT_S = 15.0
AIR_HEIGHT_M = 0.3          # above this true height the vehicle is in the air
LANDING = 4                 # MAV_LANDED_STATE_LANDING: LAND, RTL's descent
ARMED_LAND = """[scenario]
name = "land8"
description = "take off to 8 m, hold, {what}"
duration_s = {duration}

[plant]
ground_z_m = 0.0

[[firmware.schedule]]
t_s = 0.5
command = "arm"

[[firmware.schedule]]
t_s = 1.0
command = "takeoff"
altitude_m = 8.0
"""
LAND = """
[[firmware.schedule]]
t_s = {t}
command = "land"
"""
RTL = """
[[firmware.schedule]]
t_s = 9.0
command = "goto"
target_m = [6.0, 0.0, -8.0]

[[firmware.schedule]]
t_s = {t}
command = "rtl"
"""


def fly(tmp_path, command: str, params: list[str], duration_s: float = 60.0):
    path = tmp_path / "land8.toml"
    path.write_text(ARMED_LAND.format(what=command, duration=duration_s)
                    + (LAND if command == "land" else RTL).format(t=LAND_AT_S))
    return fly_to_memory(path, params)[1]


def unwind_s(land_speed_m_s: float) -> float:
    """Touchdown to low thrust: the ground holds the vehicle still while the vertical velocity loop,
    asked for the land speed v, lowers the thrust by K_p v at once and K_i v per second, from hover
    to LOW_THRUST_HOVER_KNOWN x hover (MPC_Z_VEL_MAX_DN caps v)."""
    v = min(land_speed_m_s, P["MPC_Z_VEL_MAX_DN"])
    return max(0.0, ((1.0 - LOW_THRUST_HOVER_KNOWN) * 9.81 - P["MPC_Z_VEL_P_ACC"] * v) / (P["MPC_Z_VEL_I_ACC"] * v))


FLIGHTS = [("land", 0.2), ("land", 0.3), ("land", 0.5), ("land", 3.0), ("rtl", 0.5)]


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    out = {}
    for command, speed in FLIGHTS:
        params = [f"MPC_LAND_SPEED={speed:g}"] + (["RTL_RETURN_ALT=8"] if command == "rtl" else [])
        out[command, speed] = fly(tmp_path_factory.mktemp(f"{command}{speed:g}"), command, params)
    return out


@pytest.mark.parametrize("command,speed", FLIGHTS)
def test_the_thrust_is_never_cut_in_the_air(flights, command, speed):
    """Achieved thrust >= 0.5 x hover while the true height is above 0.3 m, from the landing's start."""
    d = flights[command, speed]
    air = (d.t >= LAND_AT_S) & (-d["z_m"] > AIR_HEIGHT_M) & (d["armed"] == 1.0)
    assert air.sum() > 500                                                  # the descent was flown
    assert (d["u1_ach_n"][air] / HOVER_N).min() >= 0.5


@pytest.mark.parametrize("command,speed", FLIGHTS)
def test_the_descent_starts_without_a_thrust_step(flights, command, speed):
    """The thrust stays above m (g - MPC_ACC_DOWN_MAX), less 1 %: the velocity reference's downward
    acceleration is bounded, and the loop tracks a ramp closely (the 1 % is its tracking error and
    the tilt's share of the thrust)."""
    d = flights[command, speed]
    t0 = d.t[np.nonzero((d.t >= LAND_AT_S) & (d["landed_state"] == LANDING))[0][0]]   # the descent's start
    start = (d.t >= t0) & (d.t < t0 + 3.0)
    floor_n = P["VEH_MASS"] * (9.81 - P["MPC_ACC_DOWN_MAX"])
    assert d["u1_ach_n"][start].min() >= 0.99 * floor_n
    assert d["vd_m_s"][start].max() > 0.3                                   # and it does descend


@pytest.mark.parametrize("command,speed", FLIGHTS)
def test_touchdown_is_detected_and_disarmed_within_the_derived_bound(flights, command, speed):
    """Disarmed within unwind + LNDMC_TRIG_TIME + COM_DISARM_LAND + 0.2 s (the stages' iteration grid
    and the settling of the vertical speed at the touchdown) after the true touchdown."""
    d = flights[command, speed]
    after = d.t >= LAND_AT_S
    touchdown = d.t[np.nonzero(after & (-d["z_m"] < 0.005))[0][0]]
    disarmed = np.nonzero(after & (d["armed"] == 0.0))[0]
    assert disarmed.size, "never disarmed"
    bound = unwind_s(speed) + P["LNDMC_TRIG_TIME"] + P["COM_DISARM_LAND"] + 0.2
    assert 0.0 < d.t[disarmed[0]] - touchdown <= bound
    assert any("landed: auto-disarm" in text for _, text in d.events)


@pytest.mark.parametrize("rate_m_s", [0.2, 1.5, 4.0])
def test_a_descent_rate_step_commands_at_most_mpc_acc_down_max(rate_m_s):
    """The position controller flying a point mass (no lag) from hover at rest: a descent rate step
    (LAND's setpoint) is a ramp, so every iteration's thrust is at least m (g - MPC_ACC_DOWN_MAX)
    (level flight: no tilt share; the mass follows at once, so no tracking error adds to it)."""
    from fc_firmware.control.position import PositionController, Setpoint, State
    pc, m, dt = PositionController(P), P["VEH_MASS"], 0.01
    z, vz, thrusts = -8.0, 0.0, []
    for _ in range(300):
        thrust = pc.update(State((0.0, 0.0, z), (0.0, 0.0, vz), 0.0),
                           Setpoint(velocity_m_s=(np.nan, np.nan, rate_m_s)), dt).thrust_n
        thrusts.append(thrust)
        vz += (9.81 - thrust / m) * dt
        z += vz * dt
    assert min(thrusts) >= m * (9.81 - P["MPC_ACC_DOWN_MAX"]) - 1e-6
    assert vz == pytest.approx(min(rate_m_s, P["MPC_Z_VEL_MAX_DN"]), abs=0.02)      # and it descends


@pytest.mark.parametrize("att_mode", [1, 0])
def test_the_inertia_estimate_holds_through_the_landing(att_mode):
    """The shipped `flight` (goto legs that excite the estimator, RTL): the ground holds the vehicle
    from the touchdown until ground contact is confirmed; those samples are no free response, so
    the estimate holds from RTL's descent to the end (it jumped to 5 x under MIAC when it did not)."""
    d = fly_to_memory(SCENARIOS / "flight.toml", [f"ATT_MODE={att_mode}"])[1]
    k0 = np.nonzero(d["landed_state"] == LANDING)[0][0]
    assert d["armed"][-1] == 0.0
    for axis in ("roll", "pitch"):
        assert d[f"{axis}_j_hat"][-1] == d[f"{axis}_j_hat"][k0]
