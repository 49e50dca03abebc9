"""The estimators' parameters: appended after every existing group (MAVLink param_index unchanged),
PX4's names, defaults within their ranges."""
from fc_firmware.vehicle import state_input
from fc_firmware.estimation import attitude, health, position
from fc_firmware.parameters.param_table import ALL_GROUPS, make_param_table

ESTIMATION = (attitude.PARAMS, position.PARAMS, health.PARAMS, state_input.PARAMS)


def test_estimation_groups_come_after_the_older_groups_so_their_indices_stay():
    first = ALL_GROUPS.index(ESTIMATION[0])
    assert ALL_GROUPS[first:first + len(ESTIMATION)] == ESTIMATION
    table = make_param_table()
    before = sum(len(g.params) for g in ALL_GROUPS[:first])
    names = [p.name for g in ESTIMATION for p in g.params]
    assert [table.index(n) for n in names] == list(range(before, before + len(names)))


def test_estimation_parameters_use_px4_names():
    names = {p.name for g in ESTIMATION if g is not state_input.PARAMS for p in g.params}   # EST_*: ours
    assert {"ATT_W_ACC", "ATT_W_MAG", "ATT_W_GYRO_BIAS", "ATT_BIAS_MAX", "ATT_MAG_DECL", "ATT_ACC_COMP",
            "EKF2_GPS_DELAY", "EKF2_BARO_DELAY", "EKF2_GPS_P_GATE", "EKF2_GPS_V_GATE", "EKF2_BARO_GATE",
            "EKF2_GPS_P_NOISE", "EKF2_GPS_V_NOISE", "EKF2_BARO_NOISE", "EKF2_ACC_NOISE", "EKF2_ACC_B_NOISE",
            "EKF2_GYR_NOISE", "EKF2_REQ_NSATS", "EKF2_REQ_EPH", "EKF2_NOAID_TOUT", "EKF2_ABIAS_INIT",
            "COM_POSCTL_NAVL"} == names
