"""Real time: samples delivered late (a stalled plant, a stalled link) must never disarm the vehicle in the air.

A real firmware process (onboard estimator) flies a stand-in plant that, hovering at 5 m, keeps
150 ms, then 500 ms, then 2 s of samples back (each after the vehicle has hovered again for 2 s)
and sends each stretch all at once: the firmware rides the first two out (no mode change) and takes
the loss failsafe (AUTO.LAND) on the third; it stays armed throughout and answers the newest of the
queued samples, not each of them, but its estimator has seen every one of them: the estimate it
answers on is as right as before the stall, not the one of 2 s earlier. One flight for the three, so that the wall-clock part of the
suite flies it once."""
from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from conftest import ensure_stopped
from gcs_tools.logread import read_log
from late_plant import Hold, LatePlant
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
HOLDS = [Hold(10.0, 0.15), Hold(12.5, 0.5), Hold(15.5, 2.0)]    # COM_PLANT_LOSS_T 1 s: the third is a loss


@pytest.mark.realtime
def test_samples_late_in_the_air_never_disarm(tmp_path):
    scenario = tmp_path / "hover5.toml"
    scenario.write_text(SCENARIO)
    plant = LatePlant(scenario, duration_s=HOLDS[-1].at_s + HOLDS[-1].late_s + 2.0, holds=HOLDS)
    plant.start()
    stats = tmp_path / "fc.json"
    fw = start_firmware(plant.port, scenario, tmp_path / "fc.tlog", "--realtime", "--stats", str(stats))
    try:
        plant.join(120.0)
        _, err = fw.communicate(timeout=60)
    finally:
        ensure_stopped(fw)
    assert fw.returncode == 0, err[-3000:]
    first_us = round(HOLDS[0].at_s * 1e6)
    height_at_hold = next(h for t, h in plant.heights if t >= first_us)
    assert height_at_hold > 4.0, height_at_hold              # hovering at 5 m when the samples first stall
    assert "disarm" not in err, err[-3000:]
    assert min(h for t, h in plant.heights if t >= first_us) > 2.0     # not fallen
    for hold, late in zip(HOLDS, plant.late_times):
        assert late, hold
        after = sorted(t for t in plant.answers if t > late[0])
        assert after and all(plant.answers[t] for t in after), (hold, err[-3000:])   # armed during and after
        late_answered = [t for t in late if t in plant.answers]
        assert len(late_answered) <= 0.25 * len(late), (hold, len(late_answered), len(late))
        print(f"late {hold.late_s} s at {hold.at_s} s: {len(late)} samples queued, {len(late_answered)} answered")
    # the estimate the newest is answered on has seen the queued samples: no worse than in the hover before
    d = read_log(str(tmp_path / "fc.tlog"))
    tilt_err_deg = np.degrees(np.maximum(abs(d["roll_est_rad"] - d["roll_true_rad"]),
                                         abs(d["pitch_est_rad"] - d["pitch_true_rad"])))
    vd_err = abs(d["vd_est_m_s"] - d["vd_true_m_s"])
    hover = (d.time_us >= first_us - 1_000_000) & (d.time_us < first_us)
    for hold, late in zip(HOLDS, plant.late_times):
        i = int(np.searchsorted(d.time_us, late[-1], side="right"))       # the first sample run after the stall
        true_tilt = math.degrees(max(abs(d["roll_true_rad"][i]), abs(d["pitch_true_rad"][i])))
        print(f"after {hold.late_s} s: tilt {true_tilt:.1f} deg, estimate off {tilt_err_deg[i]:.2f} deg "
              f"(hover {tilt_err_deg[hover].max():.2f}), vd off {vd_err[i]:.2f} m/s")
        assert tilt_err_deg[i] <= tilt_err_deg[hover].max() + 2.0, (hold, tilt_err_deg[i], true_tilt)
        assert vd_err[i] <= 0.5, (hold, vd_err[i])
    fc = json.loads(stats.read_text())
    queued = sum(map(len, plant.late_times))
    assert fc["stale_samples"] >= 0.75 * queued - len(HOLDS), fc
    # ridden out below COM_PLANT_LOSS_T, AUTO.LAND on the one above it, and only from then on (a loss
    # is stamped with the firmware's time during the silence: the last sample it had before it)
    lands = [float(t) for t in re.findall(r"t=([0-9.]+) s: [^\n]*failsafe AUTO\.LAND", err)]
    before_third_us = max(t for t in plant.answers if t < plant.late_times[-1][0])
    assert lands and min(lands) >= before_third_us / 1e6, (lands, before_third_us, err[-3000:])
    print(f"stale {fc['stale_samples']} of {queued} queued, AUTO.LAND at {min(lands):.2f} s, "
          f"longest period error {fc['period_error_us_max'] / 1e3:.0f} ms, min height "
          f"{min(h for t, h in plant.heights if t >= first_us):.2f} m, longest catch-up "
          f"{fc['catch_up_us_max'] / 1e3:.1f} ms for {fc['catch_up_max_samples']} samples")
