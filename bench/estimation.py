"""Cost of the onboard estimator per 100 Hz iteration, beside the inner loop's, and the two-process
lockstep real-time factor with the estimator flying (EST_SOURCE 1) beside the truth (0), in the same run.

    python bench/estimation.py [--duration 30] [--repeats 7] [--rtf-duration 60] [--rtf-repeats 3] [--compiled]

In-process, on a recorded flight of the plant (the Fig. 7 square waves, flown on the true state)
with the sensors of the estimator tests (HIL_SENSOR every sample, HIL_GPS at 10 Hz with 150 ms
delay, PX4 Gazebo noise densities: ``tests/estimation_sim.py``):

  * the whole estimator per HIL_SENSOR (``Estimator.on_sensor`` plus the HIL_GPS at 10 Hz, and
    ``output()``), and its parts: the HIL_SENSOR validator, ``AttitudeEstimator.update``, the
    position estimator (``predict`` + ``fuse_baro`` + ``fuse_gps``);
  * the baselines: ``InnerLoop.step`` (the paper's inner loop) and ``Autopilot.step``
    (the whole per-iteration firmware step), on the same samples;

perf_counter_ns around each call: per call the median (robust to the other processes of a shared
machine), the mean and p99; repeats interleaved, medians of the repeats reported (the means'
min-max beside), and the ratio of the estimator's median to each baseline's taken within each
repeat. The garbage collector is set as in the firmware's loop (``simlink.process.quiet_gc``:
start-up objects, here the recorded inputs, frozen; collections rare).

Then the lockstep RTF of the two processes (``quadsitl run SCENARIO --duration D``, MAVLink over
loopback TCP, the default ``--spin-us``) with ``--param EST_SOURCE=1`` beside ``EST_SOURCE=0``,
interleaved, for the attitude-only ``default`` scenario (with ``EST_ALIGN=1``: it starts in
flight) and the position-control ``est_goto`` (take-off, goto legs, landing): the median of the
repeats (min-max), the firmware's compute per iteration from its statistics file, and the ratio
EST_SOURCE 1 / 0 within each repeat. Goal: >= 40 x with the estimator on. With ``--compiled``
the same flights also from the optional compiled build (setup.py's mypyc modules, built from this
tree into a temporary directory first, as bench/inprocess.py does).
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))         # the estimator tests' flight and sensor models

from gcs_tools.cli import one_blas_thread  # noqa: E402
one_blas_thread()          # as quadsitl's commands run

from estimation_sim import HOME, MAG_DECL_DEG, Noise, fly_attitude, sensor_stream  # noqa: E402

from fc_firmware.vehicle.autopilot import Autopilot  # noqa: E402
from fc_firmware.estimation.attitude import AttitudeEstimator  # noqa: E402
from fc_firmware.estimation.estimator import Estimator  # noqa: E402
from fc_firmware.estimation.inputs import GpsInput, SensorInput, SensorValidator  # noqa: E402
from fc_firmware.estimation.position import PositionEstimator  # noqa: E402
from fc_firmware.vehicle.inner_loop import InnerLoop, Sample  # noqa: E402
from fc_firmware.parameters.param_table import make_param_table  # noqa: E402
from simlink.process import quiet_gc  # noqa: E402

FIG7 = {"ATT_MODE": 1, "REF_MODE": 2, "REF_AMP_DEG": 5.0, "REF_PERIOD_S": 2.0, "REF_AXES": 3}


def _mean_us(times: list[int]) -> float:
    return statistics.fmean(times) / 1e3


def _pct_us(times: list[int], q: float) -> float:
    return sorted(times)[int(q * len(times))] / 1e3


def estimator_costs(events: list, params) -> dict[str, list[int]]:
    """ns per HIL_SENSOR of the estimator and of its parts (the parts each on fresh instances)."""
    est = Estimator(params, HOME)
    whole: list[int] = []
    pending: list[GpsInput] = []
    clock = time.perf_counter_ns
    for e in events:
        if isinstance(e, GpsInput):
            pending.append(e)
            continue
        t0 = clock()
        est.on_sensor(e)
        for g in pending:
            est.on_gps(g)
        est.output()
        whole.append(clock() - t0)
        pending.clear()
    sensors = [e for e in events if isinstance(e, SensorInput)]
    check = SensorValidator()
    validator = []
    for s in sensors:
        t0 = clock()
        check.check(s)
        validator.append(clock() - t0)
    att = AttitudeEstimator(params)
    attitude, qs = [], []
    for s in sensors:
        t0 = clock()
        a = att.update(s.time_us, s.gyro_rad_s, s.accel_m_s2, s.mag_gauss, True)
        attitude.append(clock() - t0)
        qs.append(a.q if a.valid else (1.0, 0.0, 0.0, 0.0))
    pos = PositionEstimator(params, HOME)
    position: list[int] = []
    k = -1
    for e in events:
        t0 = clock()
        if isinstance(e, GpsInput):
            pos.fuse_gps(e.time_us, e.fix_type, e.satellites_visible, e.eph_cm, e.lat_e7, e.lon_e7, e.vn_cm_s * 0.01,
                         e.ve_cm_s * 0.01)
            position[-1] += clock() - t0
            continue
        k += 1
        pos.predict(e.time_us, e.accel_m_s2, qs[k])
        pos.fuse_baro(e.time_us, e.pressure_alt_m)
        position.append(clock() - t0)
    return {"estimator": whole, "validator": validator, "attitude": attitude, "position": position}


def baseline_costs(samples: list[Sample]) -> dict[str, list[int]]:
    p = make_param_table()
    p.update({"VEH_ARM_START": 1, **FIG7})
    out: dict[str, list[int]] = {}
    clock = time.perf_counter_ns
    for name, unit in (("InnerLoop.step", InnerLoop(p)), ("Autopilot.step", Autopilot(p))):
        times = []
        for s in samples:
            t0 = clock()
            unit.step(s)
            times.append(clock() - t0)
        out[name] = times
    return out


#: (scenario, extra parameters of both runs): attitude only (starts in flight), position control
RTF_SCENARIOS = (("default", ("EST_ALIGN=1",)), ("est_goto", ()))


def lockstep_rtf(scenario: str, duration: float, params: tuple[str, ...], tree: Path = ROOT) -> dict:
    """One two-process lockstep flight (``quadsitl run``) from the sources in ``tree``: the plant's RTF
    and the firmware's statistics."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    with tempfile.TemporaryDirectory() as tmp:
        fc_stats, plant_stats = Path(tmp) / "fc.json", Path(tmp) / "plant.json"
        cmd = [sys.executable, "-m", "gcs_tools.cli", "run", scenario, "--duration", str(duration), "--no-expect",
               "--log", str(Path(tmp) / "b.tlog"), "--fc-stats", str(fc_stats), "--plant-stats", str(plant_stats),
               "--progress-s", "1000"]
        for p in params:
            cmd += ["--param", p]
        res = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
        if res.returncode != 0:
            raise SystemExit(res.stderr[-3000:])
        return {"rtf": json.loads(plant_stats.read_text())["rtf"], "fc": json.loads(fc_stats.read_text())}


def rtf_section(duration: float, repeats: int, trees: dict[str, Path]) -> None:
    """The lockstep RTF with EST_SOURCE 1 beside 0, interleaved (see the module docstring), for
    each build in ``trees``."""
    runs: dict[tuple[str, str, int], list[dict]] = {}
    for k in range(repeats):
        for build, tree in trees.items():
            for scenario, extra in RTF_SCENARIOS:
                for source in (0, 1):
                    print(f"[{k + 1}/{repeats}] {build}: quadsitl run {scenario} --duration {duration:g} --param "
                          f"EST_SOURCE={source}{''.join(' --param ' + p for p in extra)} (two processes, lockstep) ...",
                          flush=True)
                    runs.setdefault((build, scenario, source), []).append(
                        lockstep_rtf(scenario, duration, (f"EST_SOURCE={source}", *extra), tree))
    print()
    for build in trees:
        for scenario, _ in RTF_SCENARIOS:
            cols = []
            for source in (0, 1):
                r = runs[(build, scenario, source)]
                rtfs = [x["rtf"] for x in r]
                compute = statistics.median(x["fc"]["compute_us_mean"] for x in r)
                cols.append(statistics.median(rtfs))
                print(f"lockstep RTF {build:8s} {scenario:9s} EST_SOURCE {source}  {statistics.median(rtfs):6.1f} x  "
                      f"median of {repeats} ({min(rtfs):.1f}-{max(rtfs):.1f}); firmware compute {compute:.1f} us mean "
                      f"(Autopilot.step; the estimator runs before it)")
            ratio = [a["rtf"] / b["rtf"] for a, b in zip(runs[(build, scenario, 1)], runs[(build, scenario, 0)])]
            print(f"  ratio EST_SOURCE 1 / 0                 {statistics.median(ratio):6.2f}    ({min(ratio):.2f}-"
                  f"{max(ratio):.2f}; within each repeat); goal >= 40 x with the estimator on: "
                  f"{'met' if cols[1] >= 40 else 'not met'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds of the recorded flight")
    ap.add_argument("--repeats", type=int, default=7, help="interleaved repeats; medians reported")
    ap.add_argument("--rtf-duration", type=float, default=60.0, help="simulated seconds per lockstep flight")
    ap.add_argument("--rtf-repeats", type=int, default=3, help="interleaved repeats of the lockstep flights (0: none)")
    ap.add_argument("--compiled", action="store_true",
                    help="also fly the lockstep flights from the optional compiled build (built first, ~1 min)")
    a = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores, python {sys.version.split()[0]}", flush=True)
    truth = fly_attitude(a.duration, FIG7)
    events = sensor_stream(truth, Noise())
    samples = [Sample(int(truth.time_us[k]), tuple(truth.q[k]), tuple(truth.rate[k]), float(truth.pos[k, 2]),
                      (float(truth.pos[k, 0]), float(truth.pos[k, 1])), tuple(truth.vel[k]))
               for k in range(len(truth.time_us))]
    params = make_param_table()
    params.update({"ATT_MAG_DECL": MAG_DECL_DEG, "EKF2_GPS_DELAY": Noise().gps_delay_ms})
    gc.collect()
    quiet_gc()           # as both processes' loops: start-up objects (here the recorded inputs) frozen
    runs: dict[str, list[float]] = {}
    p50: dict[str, list[float]] = {}
    p99: dict[str, list[float]] = {}
    ratios: dict[str, list[float]] = {"InnerLoop.step": [], "Autopilot.step": []}
    for k in range(a.repeats):
        print(f"[{k + 1}/{a.repeats}] {len(samples)} iterations: estimator, its parts, InnerLoop.step, "
              "Autopilot.step ...", flush=True)
        costs = {**estimator_costs(events, params), **baseline_costs(samples)}
        for name, times in costs.items():
            runs.setdefault(name, []).append(_mean_us(times))
            p50.setdefault(name, []).append(_pct_us(times, 0.5))
            p99.setdefault(name, []).append(_pct_us(times, 0.99))
        for base in ratios:
            ratios[base].append(_pct_us(costs["estimator"], 0.5) / _pct_us(costs[base], 0.5))
    print()
    labels = {"estimator": "estimator per HIL_SENSOR (all)", "validator": "  HIL_SENSOR validator",
              "attitude": "  AttitudeEstimator.update", "position": "  position (predict, baro, GPS)",
              "InnerLoop.step": "InnerLoop.step", "Autopilot.step": "Autopilot.step"}
    for name, label in labels.items():
        v = runs[name]
        print(f"{label:34s} {statistics.median(p50[name]):7.1f} us median, {statistics.median(v):.1f} us mean "
              f"({min(v):.1f}-{max(v):.1f}), p99 {statistics.median(p99[name]):.1f} us")
    for base, r in ratios.items():
        print(f"ratio estimator / {base:22s} {statistics.median(r):5.2f}  ({min(r):.2f}-{max(r):.2f}; of the medians)")
    if a.rtf_repeats > 0:
        print()
        with tempfile.TemporaryDirectory() as tmp:
            trees = {"python": ROOT}
            if a.compiled:
                from inprocess import build_compiled     # bench/inprocess.py, beside this script
                print("building the compiled tree ...", flush=True)
                print(f"built in {build_compiled(Path(tmp) / 'compiled'):.0f} s", flush=True)
                trees["compiled"] = Path(tmp) / "compiled"
            rtf_section(a.rtf_duration, a.rtf_repeats, trees)


if __name__ == "__main__":
    main()
