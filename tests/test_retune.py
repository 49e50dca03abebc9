"""Parameter changes in flight keep every state: a retune rebuilds only what the change affects (pure)."""
import math

from fc_firmware.vehicle.inner_loop import InnerLoop, Sample
from fc_firmware.parameters.param_table import make_param_table
from simlink.rotation import euler_to_quat

T_US = 10_000
TILT_RAD = math.radians(30.0)


def held_at_30_deg(k: int) -> Sample:
    """The vehicle held at 30 deg roll and pitch (e.g. by a stuck hinge): a 30 deg tracking error."""
    return Sample(k * T_US, euler_to_quat(TILT_RAD, TILT_RAD, 0.0), (0.0, 0.0, 0.0), 0.0)


def fly(n: int, toggle_every: int | None, param: str = "GCS_HB_LOSS_T", values=(10.0, 11.0)) -> list:
    """n iterations in MIAC; every ``toggle_every`` iterations ``param`` alternates between ``values``."""
    p = make_param_table()
    p.update({"VEH_ARM_START": 1, "ATT_MODE": 1})
    fc = InnerLoop(p)
    outs = []
    for k in range(n):
        if toggle_every and k % toggle_every == 0:
            p.set(param, values[(k // toggle_every) % 2])
        outs.append(fc.step(held_at_30_deg(k)))
    return outs


def first_fallback(outs) -> int | None:
    return next((k for k, o in enumerate(outs) if o.control.fallback == 1.0), None)


def test_tracking_error_falls_back_after_the_trip_time():
    outs = fly(60, None)
    k = first_fallback(outs)
    trip = round(make_param_table()["SUP_TRIP_S"] / (T_US * 1e-6))
    assert k is not None and trip <= k <= trip + 1
    assert any("fallback to fixed" in e for o in outs for e in o.events)


def test_toggling_an_unrelated_parameter_does_not_reset_the_supervisor():
    """A GCS toggling GCS_HB_LOSS_T every 0.1 s must not keep a diverging MIAC from falling back."""
    assert first_fallback(fly(60, 10)) == first_fallback(fly(60, None))


def test_unrelated_parameter_changes_leave_the_flight_bit_identical():
    """Controller, estimator and integrator states survive a retune: outputs identical to the last bit."""
    quiet, toggled = fly(60, None), fly(60, 3)
    assert [o.controls for o in toggled] == [o.controls for o in quiet]
    assert [o[1:] for o in toggled] == [o[1:] for o in quiet]


def test_a_supervisor_limit_change_keeps_its_trip_counter():
    """Raising SUP_TRIP_S mid-trip extends the trip time from where the count stands, not from zero."""
    outs = fly(60, 10, "SUP_TRIP_S", (0.2, 0.25))
    k = first_fallback(outs)
    assert k is not None and k <= 26     # 0.25 s = 25 samples counted from the start, never restarted
