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
import time

import numpy as np
import pytest

from conftest import SCENARIOS, ensure_stopped
from fc_firmware.vehicle.inner_loop import GRAVITY_M_S2
from gcs_tools.engine import ANSWER, InProcessFlight
from gcs_tools.logread import read_log
from simlink.wire import through_wire
from late_plant import Hold, LatePlant
from test_estimation_flight import PERIOD_US, scripted_firmware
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


def rolled(plant, t_us: int, roll_rad: float, rate_rad_s: float):
    """The stand-in's HIL_SENSOR of a vehicle at rest but rolled by ``roll_rad`` (gravity and the field
    seen in its body frame), its gyro reading ``rate_rad_s`` about x."""
    m = plant.sensor(t_us)
    c, s = math.cos(roll_rad), math.sin(roll_rad)
    m.yacc, m.zacc = m.yacc - GRAVITY_M_S2 * s, m.zacc + GRAVITY_M_S2 * (1.0 - c)      # its noise kept
    m.ymag, m.zmag = c * m.ymag + s * m.zmag, -s * m.ymag + c * m.zmag
    m.xgyro += rate_rad_s
    return m


def test_the_samples_queued_in_one_read_all_reach_the_estimator_and_only_the_newest_is_answered(tmp_path):
    """Deterministic (a scripted plant, no wall clock): after 1 s at rest, 2 s of samples in one write,
    the vehicle rolling 0.2 rad/s meanwhile: the estimate answered on has rolled with it (not the one
    of 2 s earlier), no time jump is refused, no sensor reported lost, one answer, the rest stale."""
    log, stats = tmp_path / "fc.tlog", tmp_path / "fc.json"
    rate, at_rest, queued = 0.2, 100, 200
    with scripted_firmware(log, stats) as (plant, finish):
        batch: list = []
        for k in range(at_rest + queued):
            t = k * PERIOD_US
            roll = rate * max(k - at_rest, 0) * PERIOD_US / 1e6
            msgs = [plant.truth(t)] + ([plant.gps(t)] if k % 10 == 0 else [])
            msgs.append(rolled(plant, t, roll, rate if k > at_rest else 0.0))
            if k < at_rest:
                plant.send(*msgs)
                plant.answer(t)
            else:
                batch += msgs
        plant.send(*batch)
        newest = plant.answer((at_rest + queued - 1) * PERIOD_US)
        err = finish()
    assert newest.mode & 128 == 0 and len(plant.answers) == at_rest + 1       # disarmed on the bench; one answer
    for text in ("ahead: ignored", "re-synced", " lost", "not fused"):
        assert text not in err, (text, err[-2000:])
    d = read_log(str(log))
    assert d.time_us[-1] == newest.time_usec and len(d.time_us) == at_rest + 1
    roll_deg = math.degrees(rate * (queued - 1) * PERIOD_US / 1e6)
    assert abs(math.degrees(d["roll_est_rad"][-1]) - roll_deg) <= 1.0, (d["roll_est_rad"][-1], roll_deg)
    summary = json.loads(stats.read_text())
    assert summary["stale_samples"] == queued - 1 == summary["caught_up_samples"], summary
    assert summary["missed_samples"] == 0 and summary["implausible_time"] == 0, summary
    print(f"{queued - 1} samples caught up in {summary['catch_up_us_max'] / 1e3:.1f} ms, "
          f"roll estimate {math.degrees(d['roll_est_rad'][-1]):.2f} deg against {roll_deg:.2f}")


def fly_scripted(name: str, log: str, queued_us: set[int] = frozenset(), late_us: set[int] = frozenset()) -> int:
    """``name`` flown by the in-process engine (deterministic), except that each sample in ``queued_us`` reaches
    the firmware in one read with the next, as after a late answer in real time (the plant holds the last
    command over its period, the firmware catches it up and answers only the next), and that each answer to a
    sample in ``late_us`` reaches the plant after its period (the plant keeps the previous command over it;
    nothing in the sample times shows it). Returns the stale count."""
    flight = InProcessFlight(SCENARIOS / f"{name}.toml", log, progress_s=1e9)
    fw, box, pending = flight.fw, flight.box, []

    def wired(out) -> list:         # the sample's messages as the firmware's link decodes them
        return [through_wire(m) for m in (*out.messages, *out.texts) if type(m).id not in flight.ignored]
    try:
        while not flight.done:
            out = flight.sample()
            if out.time_us in queued_us:
                pending = wired(out)
            elif pending:
                fw.read_ns = time.perf_counter_ns()
                fw.handle_batch(box, pending + wired(out))
                pending = []
                flight.command(next(m for m in box.sent if type(m) is ANSWER and m.time_usec == out.time_us))
                box.sent.clear()
            else:
                answer = flight.firmware(out)
                if out.time_us not in late_us:
                    flight.command(answer)
            flight.step()
    finally:
        fw.close()
    return fw.stats.stale_samples


def j_hat_off(clean, other, from_us: int) -> float:
    """The largest relative difference of roll and pitch J_hat between two logs of a flight, on the samples
    both have from ``from_us`` on."""
    kept = np.isin(clean.time_us, other.time_us)
    a = {c: clean[c][kept] for c in ("roll_j_hat", "pitch_j_hat")}
    after = other.time_us >= from_us
    return max(float(np.max(np.abs(other[c][after] - a[c][after]) / a[c][after])) for c in a)


def test_a_sample_queued_behind_the_next_leaves_miacs_inertia_estimate_where_it_was(tmp_path):
    """MIAC on the default scenario (J 0.01, then 0.04 / 0.03 from 10 s), a sample now and then queued behind
    the next (the controllers never run on it): the estimate's regression restarts there instead of spanning
    the gap as one period, so J_hat stays in the scenario's 2 % band around the true inertia, within 0.5 % of
    the flight without queued samples; spanning the gap threw it 9 % off for seconds."""
    queued = {5_000_000, 7_820_000, 15_500_000, 18_000_000}
    clean, gapped = str(tmp_path / "clean.tlog"), str(tmp_path / "gapped.tlog")
    assert fly_scripted("default", clean) == 0
    assert fly_scripted("default", gapped, queued) == len(queued)
    a, b = read_log(clean), read_log(gapped)
    assert len(b.time_us) == len(a.time_us) - len(queued)
    t = b.time_us
    for axis, j_after in (("roll", 0.04), ("pitch", 0.03)):
        for lo, hi, j_true in ((3.0, 10.0, 0.01), (13.0, 20.0, j_after)):
            window = (t >= lo * 1e6) & (t < hi * 1e6)
            off = np.abs(b[f"{axis}_j_hat"][window] - j_true) / j_true
            assert off.max() <= 0.02, (axis, lo, off.max(), t[window][np.argmax(off)])
    assert j_hat_off(a, b, 0) <= 0.005


def test_behind_a_motor_lag_the_rotor_model_holds_the_last_command_over_the_gap(tmp_path, monkeypatch):
    """rotorpy_x_fig7 (MIAC behind a 50 ms motor lag, MOT_TAU_S): samples queued behind the next at 4, 5.5 and 7 s.
    The firmware's rotor model holds the last command over each skipped interval, as the rotors did, so the
    first regression after the gap starts from the right rotor speeds: Ĵ within 0.03 % of the flight without
    queued samples (0.014 % measured); without the hold 0.07 %."""
    from fc_firmware.control import motors
    queued = {4_000_000, 5_500_000, 7_000_000}

    def worst_after_gaps(log: str) -> float:
        assert fly_scripted("rotorpy_x_fig7", log, queued) == len(queued)
        return j_hat_off(a, read_log(log), min(queued))

    fly_scripted("rotorpy_x_fig7", str(tmp_path / "clean.tlog"))
    a = read_log(str(tmp_path / "clean.tlog"))
    assert worst_after_gaps(str(tmp_path / "held.tlog")) <= 3e-4
    monkeypatch.setattr(motors.MotorModel, "keep_command", lambda self, intervals: None)
    assert worst_after_gaps(str(tmp_path / "not_held.tlog")) > 3e-4        # what the hold is for


def test_answers_late_at_the_plant_leave_miacs_estimate_within_2_percent(tmp_path):
    """default, 40 answers (seeded, 3–20 s) that reach the plant after their period: it keeps the previous command
    over those intervals while the firmware's regression takes its own (nothing in the sample times shows it).
    Between two samples the command changes little: Ĵ within 2 % of the flight without late answers (1.7 %)."""
    rng = np.random.default_rng(1)
    late = {int(k) * 10_000 for k in rng.choice(np.arange(300, 2000), 40, replace=False)}
    clean, delayed = str(tmp_path / "clean.tlog"), str(tmp_path / "late.tlog")
    fly_scripted("default", clean)
    fly_scripted("default", delayed, late_us=late)
    assert j_hat_off(read_log(clean), read_log(delayed), 3_000_000) <= 0.02
