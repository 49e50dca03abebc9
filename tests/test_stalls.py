"""Real time: samples delivered late (a stalled plant, a stalled link) must never disarm the vehicle in the air.

A real firmware process (onboard estimator) flies a stand-in plant that, hovering at 5 m, keeps
150 ms, 500 ms or 2 s of samples back and then sends them all at once: the firmware rides the
first two out (no mode change) and takes the loss failsafe (AUTO.LAND) on the third; it stays armed
throughout and answers the newest of the queued samples, not each of them."""
from __future__ import annotations

import json

import pytest

from conftest import ensure_stopped
from late_plant import LatePlant
from test_peers import start_firmware

SCENARIO = """[scenario]
duration_s = 30.0
[plant]
ground_z_m = 0.0
[firmware.params]
EST_SOURCE = 1
EKF2_GPS_DELAY = 120
MIS_TAKEOFF_ALT = 5.0
[[firmware.schedule]]
t_s = 1.0
command = "arm"
[[firmware.schedule]]
t_s = 2.0
command = "takeoff"
"""
HOLD_AT_S = 10.0


@pytest.mark.realtime
@pytest.mark.parametrize("late_s", [0.15, 0.5, 2.0])
def test_samples_late_in_the_air_never_disarm(tmp_path, late_s):
    scenario = tmp_path / "hover5.toml"
    scenario.write_text(SCENARIO)
    plant = LatePlant(scenario, duration_s=HOLD_AT_S + late_s + 2.0, hold_at_s=HOLD_AT_S, late_s=late_s)
    plant.start()
    stats = tmp_path / "fc.json"
    fw = start_firmware(plant.port, scenario, tmp_path / "fc.tlog", "--realtime", "--stats", str(stats))
    try:
        plant.join(120.0)
        _, err = fw.communicate(timeout=60)
    finally:
        ensure_stopped(fw)
    assert fw.returncode == 0, err[-3000:]
    height_at_hold = next(h for t, h in plant.heights if t >= HOLD_AT_S * 1e6)
    assert height_at_hold > 4.0, height_at_hold              # hovering at 5 m when the samples stall
    after = sorted(t for t in plant.answers if t > plant.late_times[0])
    assert after and all(plant.answers[t] for t in after), err[-3000:]    # armed before, during and after
    assert "disarm" not in err, err[-3000:]
    assert min(h for t, h in plant.heights if t >= HOLD_AT_S * 1e6) > 2.0     # not fallen
    late_answered = [t for t in plant.late_times if t in plant.answers]
    assert len(late_answered) <= 0.25 * len(plant.late_times), (len(late_answered), len(plant.late_times))
    fc = json.loads(stats.read_text())
    assert fc["stale_samples"] >= 0.75 * len(plant.late_times) - 1, fc
    lands = "failsafe AUTO.LAND" in err
    assert lands == (late_s >= 1.0), err[-3000:]               # COM_PLANT_LOSS_T 1 s: ridden out below, LAND above
    print(f"late {late_s} s: {len(plant.late_times)} samples queued, {len(late_answered)} answered, "
          f"stale {fc['stale_samples']}, longest period error {fc['period_error_us_max'] / 1e3:.0f} ms")
