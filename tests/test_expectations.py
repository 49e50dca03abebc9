"""Expectations ([[expect]] tables): each metric against an independent computation on synthetic
flights, the units and windows, and every kind of bad input (named before anything flies)."""
import math
import statistics

import numpy as np
import pytest
from scipy.optimize import brentq

from fc_firmware.parameters.config import load_firmware_table
from fc_firmware.parameters.param_table import make_param_table
from gcs_tools import expectations as ex
from gcs_tools import safety
from gcs_tools import run as run_mod
from gcs_tools.logread import FlightData, StatusText
from sitl_plant import scenario as scenario_mod

T_US = 10_000          # sample period of the synthetic flights
T = T_US / 1e6


def flight(n: int, events=(), time_us=None, **columns) -> FlightData:
    """n samples every T; every log column 0 unless given."""
    cols = {c: np.zeros(n) for c in ex.COLUMNS}
    cols.update({k: np.asarray(v, dtype=float) for k, v in columns.items()})
    t = np.arange(n, dtype=np.int64) * T_US if time_us is None else np.asarray(time_us, dtype=np.int64)
    texts = [StatusText(time_us, 6, text) for time_us, text in events]
    return FlightData(t, cols, list(events), texts)


def expect(duration_s: float = 2.0, **table) -> ex.Expectation:
    (e,) = ex.parse([table], "synthetic.toml", duration_s, T_US)
    return e


def judge(data: FlightData, **table) -> ex.Result:
    """``table`` checked for a flight as long as ``data`` and evaluated on it."""
    return ex.evaluate_one(expect((int(data.time_us[-1]) + T_US) / 1e6, **table), data, T_US)


def window_indices(t0: float, t1: float) -> range:
    """Samples k (at k*T) with t0 <= k*T < t1, by integer arithmetic (independent of the masks)."""
    return range(-(-round(t0 * 1e6) // T_US), -(-round(t1 * 1e6) // T_US))


# ------------------------------------------------------------------ metrics

def test_value_metrics_match_plain_python_over_the_window():
    rng = np.random.default_rng(7)
    x = rng.normal(0.0, 0.2, 200)
    d = flight(200, roll_rad=x)
    ks = window_indices(0.5, 1.37)
    deg = [math.degrees(x[k]) for k in ks]
    expected = {"max_abs": max(abs(v) for v in deg), "rms": math.sqrt(statistics.fmean(v * v for v in deg)),
                "mean": statistics.fmean(deg), "final": deg[-1], "min": min(deg), "max": max(deg)}
    for metric, value in expected.items():
        r = judge(d, metric=metric, column="roll_rad", unit="deg", t_s=[0.5, 1.37], max=1e9)
        assert r.measured == pytest.approx(value, rel=1e-12), metric
        assert r.passed and r.unit == "deg"
    assert not judge(d, metric="max_abs", column="roll_rad", unit="deg", t_s=[0.5, 1.37], max=0.9 * expected["max_abs"]).passed


def test_bounds_are_inclusive_and_name_the_side():
    d = flight(100, z_m=np.linspace(0.0, -0.99, 100))          # final -0.99 m
    assert judge(d, metric="final", column="z_m", unit="m", min=-0.99, max=-0.99).passed
    low = judge(d, metric="final", column="z_m", unit="cm", min=-50.0)
    assert not low.passed and low.measured == pytest.approx(-99.0) and "below the minimum -50" in low.reason
    high = judge(d, metric="final", column="z_m", unit="mm", max=-1000.0)
    assert not high.passed and "above the maximum -1000" in high.reason


def test_difference_of_two_columns_and_angle_errors_wrap():
    yaw = np.full(100, math.radians(179.0))
    ref = np.full(100, math.radians(-179.0))                   # 2 deg apart across +-180
    r = judge(flight(100, yaw_rad=yaw, yaw_ref_rad=ref), metric="max_abs", column="yaw_rad - yaw_ref_rad",
              unit="deg", max=2.5)
    assert r.measured == pytest.approx(2.0, abs=1e-9) and r.passed
    v = np.linspace(0.0, 3.0, 100)
    r = judge(flight(100, vn_m_s=v, vn_ref_m_s=v + 0.25), metric="rms", column="vn_m_s-vn_ref_m_s", unit="km_h", max=1)
    assert r.measured == pytest.approx(0.9)                    # 0.25 m/s = 0.9 km/h


def second_order(t, zeta, wn):
    wd = wn * math.sqrt(1 - zeta * zeta)
    return 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta * zeta) * np.sin(wd * t))


def test_overshoot_and_settling_of_a_second_order_step_match_the_closed_form():
    zeta, wn, step_s, amp = 0.3, 12.0, 0.5, 10.0
    n = 300
    t = np.arange(n) * T
    y = np.where(t >= step_s, amp * second_order(np.maximum(t - step_s, 0.0), zeta, wn), 0.0)
    d = flight(n, roll_rad=np.radians(y))
    r = judge(d, metric="overshoot_pct", column="roll_rad", unit="deg", reference=amp, step_s=step_s, max=50)
    closed = 100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta * zeta))
    assert r.measured == pytest.approx(closed, abs=0.5)        # sampled peak at most a sample away
    assert r.measured <= closed + 1e-9
    # 2 % settling: the last time the continuous response crosses the band, found by root finding
    band = 0.02
    def excess(s):
        return abs(second_order(np.array([s]), zeta, wn)[0] - 1) - band
    grid = np.linspace(0.01, t[-1] - step_s, 20000)
    last_out = grid[np.flatnonzero(np.array([excess(s) for s in grid]) > 0)[-1]]
    t_settle = brentq(excess, last_out, last_out + grid[1] - grid[0])
    r = judge(d, metric="settling_time_s", column="roll_rad", unit="deg", reference=amp, step_s=step_s,
              band_pct=2.0, max=5)
    assert t_settle <= r.measured <= t_settle + T + 1e-9
    absolute = judge(d, metric="settling_time_s", column="roll_rad", unit="deg", reference=amp, step_s=step_s,
                     band=0.2, max=5)
    assert absolute.measured == r.measured                     # 2 % of 10 deg = 0.2 deg
    never = judge(d, metric="settling_time_s", column="roll_rad", unit="deg", reference=amp, step_s=step_s,
                  band_pct=2.0, t_s=[0.0, 0.8], max=5)
    assert never.measured == math.inf and not never.passed and "not settled" in never.reason


def test_steps_of_a_reference_column_each_judged_worst_reported():
    """A square wave; after edge i the response overshoots by a_i of the step (known)."""
    n, period = 600, 100                                        # an edge every 1 s
    k = np.arange(n)
    ref = np.where((k // period) % 2 == 0, 5.0, -5.0)
    edge_of = k // period
    amps = np.array([0.0, 0.04, 0.12, 0.07, 0.10, 0.05])       # overshoot fraction after edge i
    bump = np.sin(np.pi * (k % period) / period) ** 2           # 0 at the edge, peak mid-way
    y = ref + amps[edge_of] * np.sign(ref - np.roll(ref, period)) * 10.0 * bump
    d = flight(n, pitch_rad=np.radians(y), pitch_ref_rad=np.radians(ref))
    table = dict(metric="overshoot_pct", column="pitch_rad", reference="pitch_ref_rad", t_s=[1.0, 6.0])
    hi = judge(d, **table, max=11.0)
    assert hi.measured == pytest.approx(12.0, abs=1e-6) and not hi.passed   # edges 1..5: worst 12 %
    lo = judge(d, **table, min=4.5)
    assert lo.measured == pytest.approx(4.0, abs=1e-6) and not lo.passed    # the smallest
    both = judge(d, **table, min=3.0, max=12.5)
    assert both.passed and both.measured == pytest.approx(12.0, abs=1e-6)    # least margin: 0.5 to 12.5
    part = judge(d, **dict(table, t_s=[2.5, 4.6]), max=100)                 # edges at 3 and 4 (its peak at 4.5)
    assert part.measured == pytest.approx(10.0, abs=1e-6)
    none = judge(d, **dict(table, t_s=[1.2, 1.8]), max=100)
    assert not none.passed and "no step" in none.reason


def test_converged_within_s_matches_the_exponential():
    tau, target = 0.4, 0.03
    n = 500
    t = np.arange(n) * T
    j = target * (1 - 0.5 * np.exp(-(t - 1.0) / tau))          # from 1 s: half way, converging
    d = flight(n, pitch_j_hat=np.where(t >= 1.0, j, 0.001))
    r = judge(d, metric="converged_within_s", column="pitch_j_hat", unit="kg_m2", value=target, rel_pct=2.0,
              t_s=[1.0, 5.0], max=3.0)
    t_in = tau * math.log(0.5 / 0.02)                           # 0.5 e^(-t/tau) = 2 %
    assert t_in <= r.measured <= t_in + T and r.passed
    # leaving the band before the window ends: never converged
    d.columns["pitch_j_hat"][-3:] = 2 * target
    r = judge(d, metric="converged_within_s", column="pitch_j_hat", unit="kg_m2", value=target, rel_pct=2.0,
              t_s=[1.0, 5.0], max=3.0)
    assert r.measured == math.inf and not r.passed and "outside the band" in r.reason


def test_events_by_text_and_regex_in_the_window():
    long = "MIAC fallback to fixed: roll " + "x" * 40 + " saturated"            # two chunks in the log
    events = [(0, "armed"), (1_500_000, long), (2_500_000, "disarmed")]
    d = flight(300, events=events)
    assert judge(d, metric="event", text="armed").measured == 2      # "armed" and "disarmed"
    assert judge(d, metric="event", regex="^armed$").measured == 1
    assert not judge(d, metric="event", text="armed", t_s=[0.5, 2.0]).passed
    r = judge(d, metric="no_event", text="fallback")
    assert not r.passed and r.measured == 1 and "1.5 s" in r.reason
    assert judge(d, metric="no_event", text="fallback", t_s=[2.0, 3.0]).passed
    assert judge(d, metric="event", regex="arm", min=2, max=2).passed
    assert judge(d, metric="event", regex="fallback.*saturated$").measured == 1   # the joined text


def test_a_long_statustext_in_a_real_log_matches_whole(tmp_path):
    """The firmware's log splits a text longer than 50 bytes into chunks; the reader joins them."""
    from fc_firmware.logger.flightlog import FlightLog
    from fc_firmware.logger.records import ADAPT_FIELDS, CONTROL_FIELDS
    from gcs_tools.logread import read_log
    path = tmp_path / "t.tlog"
    log = FlightLog(str(path))
    text = "MRAC fallback to fixed: pitch " + "rate limit exceeded for longer than SUP_TRIP_S " * 2
    for k in range(100):
        if k == 42:
            log.event(k * T_US, text)
        log.record(k * T_US, (0.0,) * len(CONTROL_FIELDS), (0.0,) * len(ADAPT_FIELDS))
    log.close()
    d = read_log(str(path))
    assert len(d.events) == 3                                   # 112 bytes: three chunks
    r = judge(d, metric="event", regex=r"^MRAC fallback.*SUP_TRIP_S $", min=1, max=1)
    assert r.passed and "0.42 s" in r.reason


def test_saturated_and_missed_samples_are_counted():
    n = 200
    lim2, lim4 = np.zeros(n), np.zeros(n)
    lim2[[10, 11, 50]] = 1.0
    lim4[[11, 120]] = -1.0
    d = flight(n, lim_u2=lim2, lim_u4=lim4)
    assert judge(d, metric="saturated_samples", max=0).measured == 4            # samples 10, 11, 50, 120
    assert judge(d, metric="saturated_samples", column="lim_u4", max=0).measured == 2
    assert judge(d, metric="saturated_samples", t_s=[0.2, 2.0], max=0).measured == 2
    keep = np.ones(n, dtype=bool)
    keep[[40, 41, 42, 100]] = False
    times = np.arange(n) * T_US
    gappy = flight(int(keep.sum()), time_us=times[keep])
    assert judge(gappy, metric="missed_samples", max=0).measured == 4
    assert judge(gappy, metric="missed_samples", t_s=[0.405, 2.0], max=0).measured == 3   # 0.41, 0.42, 1.0 gone
    assert judge(gappy, metric="missed_samples", t_s=[0.5, 2.0], max=0).measured == 1
    assert judge(flight(n), metric="missed_samples", max=0).passed


def test_nan_and_a_short_log_are_not_passes():
    x = np.zeros(200)
    x[150] = np.nan                                            # e.g. a reference not controlled then
    r = judge(flight(200, north_ref_m=x), metric="max_abs", column="north_m - north_ref_m", unit="m", max=1)
    assert not r.passed and math.isnan(r.measured) and "NaN" in r.reason
    e = expect(2.0, metric="max_abs", column="roll_rad", unit="deg", max=1.0)
    r = ex.evaluate_one(e, flight(120), T_US)                  # the log stops at 1.19 s of 2 s
    assert not r.passed and "ends at 1.19 s" in r.reason
    assert not ex.evaluate_one(e, flight(0), T_US).passed


def test_a_column_the_log_does_not_have_is_not_a_pass_and_says_why():
    """A table on the onboard estimate's columns judged on a log flown on the truth (no array 4)."""
    data = flight(200)
    for name in ex.ESTIMATION_COLUMNS:
        del data.columns[name]
    r = judge(data, metric="rms", column="roll_est_rad - roll_true_rad", unit="deg", max=0.3)
    assert not r.passed and math.isnan(r.measured) and "no column roll_est_rad" in r.reason
    assert "EST_SOURCE 1" in r.reason


def test_every_log_column_has_a_unit_from_its_name():
    assert all(ex.column_unit(c) in ex.CONVERSIONS for c in ex.COLUMNS)
    assert [ex.column_unit(c) for c in ("roll_rad", "roll_rate_rad_s", "vn_m_s", "z_m", "u4_nm", "u1_n",
                                        "battery_v", "battery_a", "battery_used_mah", "roll_j_hat",
                                        "pitch_xg_angle", "roll_mrac_v", "lim_u1", "battery_remaining")] == [
        "rad", "rad_s", "m_s", "m", "nm", "n", "v", "a", "mah", "kg_m2", "rad", "1", "1", "1"]


# ------------------------------------------------------------------ bad input

BASE = '[scenario]\nduration_s = 5.0\n[firmware.params]\nVEH_ARM_START = 1\n'


@pytest.mark.parametrize("table,match", [
    ('metric = "peak"\ncolumn = "roll_rad"', r"\[expect #2\] metric = 'peak': unknown metric; allowed: max_abs, rms"),
    ('column = "roll_rad"', r"\[expect #2\]: missing key 'metric'"),
    ('metric = "max"\ncolumn = "roll_rad"\nunit = "deg"\nmax = 1\nband = 2',
     r"unknown key 'band' for metric max; allowed: column, laws, max, metric, min, name, t_s, unit"),
    ('metric = "max"\ncolumn = "rol_rad"\nunit = "deg"\nmax = 1', r"column = 'rol_rad': not a log column; did you mean roll_rad"),
    ('metric = "max"\ncolumn = "roll_rad - z_m"\nunit = "deg"\nmax = 1', r"cannot subtract z_m \[m\] from roll_rad \[rad\]"),
    ('metric = "max"\ncolumn = "roll_rad - nope"\nunit = "deg"\nmax = 1', r"'nope' is not a log column"),
    ('metric = "max"\ncolumn = "roll_rad"\nunit = "m"\nmax = 1', r"unit = 'm': roll_rad is in rad; allowed: rad, deg"),
    ('metric = "max"\ncolumn = "roll_rad"\nmax = 1', r"missing key 'unit'.*roll_rad is in rad: allowed rad, deg"),
    ('metric = "max"\ncolumn = "roll_rad"\nunit = "deg"\nmax = 1\nt_s = [4.0, 6.0]',
     r"t_s = \[4.0, 6.0\]: window outside the flight; the flight lasts 5 s"),
    ('metric = "max"\ncolumn = "roll_rad"\nunit = "deg"\nmax = 1\nt_s = [3.0, 2.0]', r"window outside the flight"),
    ('metric = "max"\ncolumn = "roll_rad"\nunit = "deg"\nmax = 1\nt_s = 3.0', r"t_s = 3.0: expected \[from, to\]"),
    ('metric = "max"\ncolumn = "roll_rad"\nunit = "deg"\nmax = 1\nt_s = [1.001, 1.002]', r"no sample in the window"),
    ('metric = "max"\ncolumn = "roll_rad"\nunit = "deg"\nmax = "4"', r"max = '4': expected a finite number"),
    ('metric = "max"\ncolumn = "roll_rad"\nunit = "deg"\nmax = nan', r"max = nan: expected a finite number"),
    ('metric = "max"\ncolumn = "roll_rad"\nunit = "deg"\nmin = 2\nmax = 1', r"min = 2: greater than max = 1"),
    ('metric = "max"\ncolumn = "roll_rad"\nunit = "deg"', r"missing bound: give min, max or both"),
    ('metric = "no_event"\ntext = "x"\nmax = 1', r"no_event takes no bound"),
    ('metric = "event"\ntext = "x"\nregex = "y"', r"exactly one of 'text'"),
    ('metric = "event"\nregex = "(("', r"regex = '\(\(': not a regular expression"),
    ('metric = "overshoot_pct"\ncolumn = "roll_rad"\nunit = "deg"\nreference = 10.0\nmax = 1', r"missing key 'step_s'"),
    ('metric = "overshoot_pct"\ncolumn = "roll_rad"\nreference = 10.0\nstep_s = 1.0\nmax = 1', r"missing key 'unit'"),
    ('metric = "overshoot_pct"\ncolumn = "roll_rad"\nunit = "deg"\nreference = 10.0\nstep_s = 9.0\nmax = 1',
     r"step_s = 9.0: outside the flight"),
    ('metric = "overshoot_pct"\ncolumn = "roll_rad"\nunit = "deg"\nreference = 10.0\nstep_s = 1.0\nt_s = [2.0, 5.0]\nmax = 1',
     r"step_s = 1.0: outside the window t_s = \[2, 5\]"),
    ('metric = "overshoot_pct"\ncolumn = "roll_rad"\nreference = "roll_ref_rad"\nstep_s = 1.0\nmax = 1',
     r"step_s = 1.0: only with a numeric reference"),
    ('metric = "overshoot_pct"\ncolumn = "roll_rad"\nreference = "z_ref_m"\nmax = 1', r"z_ref_m is in m, the column in rad"),
    ('metric = "settling_time_s"\ncolumn = "roll_rad"\nreference = "roll_ref_rad"\nmax = 1', r"exactly one of 'band_pct'"),
    ('metric = "settling_time_s"\ncolumn = "roll_rad"\nreference = "roll_ref_rad"\nband_pct = -2\nmax = 1',
     r"band_pct = -2: expected a number > 0"),
    ('metric = "converged_within_s"\ncolumn = "roll_j_hat"\nunit = "kg_m2"\nvalue = 0\nrel_pct = 2\nmax = 3',
     r"value = 0: expected a number other than 0"),
    ('metric = "converged_within_s"\ncolumn = "roll_j_hat"\nunit = "kg_m2"\nvalue = 0.01\nmax = 3', r"missing key 'rel_pct'"),
    ('metric = "saturated_samples"\ncolumn = "roll_rad"\nmax = 0', r"not a log column; allowed: lim_u1, lim_u2, lim_u3, lim_u4"),
])
def test_bad_expectations_stop_before_flying_naming_file_table_and_key(tmp_path, table, match):
    f = tmp_path / "bad.toml"
    f.write_text(BASE + '[[expect]]\nmetric = "event"\ntext = "armed"\n[[expect]]\n' + table + "\n")
    with pytest.raises(ex.ExpectationError, match=match) as info:
        run_mod.validate(f)                                   # what quadsitl run and check call first
    assert str(info.value).startswith(f"{f}: ")


def test_expect_must_be_an_array_of_tables(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('expect = 3\n' + BASE)
    with pytest.raises(ex.ExpectationError, match=r"expect must be an array of tables"):
        run_mod.validate(f)


def test_run_does_not_judge_a_flight_shortened_below_a_window(tmp_path):
    """--duration ends the flight before a window: run flies, notes it and judges nothing (exit 0)."""
    from conftest import run_sitl
    f = tmp_path / "w.toml"
    f.write_text(BASE + '[[expect]]\nmetric = "max_abs"\ncolumn = "roll_rad"\nunit = "deg"\nt_s = [3.0, 5.0]\nmax = 0\n')
    res = run_sitl(f, tmp_path / "w.tlog", "--duration", "1")
    assert res.returncode == 0, res.stderr
    assert ("note: the scenario's expectations are not evaluated: --duration 1 s shortens the flight of "
            "5 s they are written for") in res.stderr
    assert "max_abs" not in res.stdout


#: shipped scenarios without expectations: vehicles for ground stations (they last 10^6 s)
NO_EXPECTATIONS = ("hover",)


def test_shipped_scenarios_carry_expectations_the_firmware_ignores():
    assert {"fig4", "fig5_1x", "fig5_2x", "fig5_4x", "fig7", "fig7_fixed", "fig9"} <= set(scenario_mod.shipped())
    for name in scenario_mod.shipped():
        path = scenario_mod.resolve(name)
        sc = run_mod.validate(path)
        own = [e for e in ex.for_scenario(sc) if e.metric != ex.SAFETY]
        assert bool(own) == (name not in NO_EXPECTATIONS), name
        assert [e.name for e in ex.for_scenario(sc) if e.metric == ex.SAFETY] == list(safety.INVARIANTS)   # built in
        load_firmware_table(make_param_table(), str(path))     # the firmware reads the same file


def test_the_examples_in_the_docs_are_valid(tmp_path):
    import re
    from conftest import ROOT
    for doc in ("expectations.md", "running.md"):
        blocks = re.findall(r"```toml\n(.*?)```", (ROOT / "docs" / doc).read_text(), re.S)
        tables = [b[b.index("[[expect]]"):] for b in blocks if "[[expect]]" in b]
        assert tables, doc
        for k, text in enumerate(tables):
            f = tmp_path / f"{doc}-{k}.toml"
            f.write_text('[scenario]\nduration_s = 12.0\n' + text)
            assert ex.for_scenario(run_mod.validate(f)), (doc, text)


def test_an_estimation_column_of_a_truth_mode_flight_is_a_failed_expectation_with_the_reason(tmp_path):
    """The estimation array is logged only with EST_SOURCE 1: its columns are missing, not a crash."""
    from conftest import run_sitl
    f = tmp_path / "e.toml"
    f.write_text(BASE + '[[expect]]\nmetric = "max_abs"\ncolumn = "roll_est_rad - roll_true_rad"\nunit = "deg"\n'
                 'max = 1\n[[expect]]\nmetric = "max"\ncolumn = "accel_bias_n_m_s2"\nunit = "m_s2"\nmax = 1\n')
    res = run_sitl(f, tmp_path / "e.tlog", "--duration", "5", "--inprocess")
    assert res.returncode == 1 and "Traceback" not in res.stderr, res.stderr
    assert "the log has no column roll_est_rad, roll_true_rad (the estimation columns are logged only with " \
           "EST_SOURCE 1)" in res.stdout
