"""The paper's height loop started in the air (pure, synthetic time): bumpless from the first height."""
import math

from fc_firmware.vehicle.inner_loop import GRAVITY_M_S2, InnerLoop, Sample
from fc_firmware.parameters.param_table import make_param_table

T_US = 10_000
Q_LEVEL = (1.0, 0.0, 0.0, 0.0)


def first_thrusts(z0_m: float, n: int = 20) -> list[float]:
    """u1 [N] of the first ``n`` iterations of a vehicle started armed in the air (VEH_ARM_START) at
    NED height ``z0_m`` while the paper's loop holds HGT_SP_M (0: the start point), the height
    measured moving from z0 to the reference at the prefilter's own rate (the vehicle follows it)."""
    p = make_param_table()
    p.update({"VEH_ARM_START": 1})
    fc = InnerLoop(p)
    pole = p["HGT_PF_POLE"]
    return [fc.step(Sample(k * T_US, Q_LEVEL, (0.0, 0.0, 0.0), z0_m * pole ** k)).control.u1_n for k in range(n)]


def test_started_in_the_air_off_the_reference_the_height_loop_starts_at_hover_thrust():
    """9 cm above the reference (a first height estimate one barometer sample off): the loop starts
    at the weight and stays near it as the reference glides from there, instead of commanding
    HGT_U1_MIN (the step of 9 cm through the PDT1's -70 N/m) in its first iteration."""
    hover_n = make_param_table()["VEH_MASS"] * GRAVITY_M_S2
    u1 = first_thrusts(-0.09)
    assert all(abs(u / hover_n - 1.0) < 0.05 for u in u1), [round(u, 2) for u in u1]


def test_started_at_the_reference_the_start_changes_nothing():
    """At the start point (the truth's first height, the paper's figures) the first commands are the
    weight exactly, as before: the figures' logs stay bit-identical."""
    hover_n = make_param_table()["VEH_MASS"] * GRAVITY_M_S2
    assert all(math.isclose(u, hover_n, rel_tol=0.0, abs_tol=0.0) for u in first_thrusts(0.0))
