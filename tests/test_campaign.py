"""Campaign files (gcs_tools.campaign), the results store and the in-memory log (no cluster here:
tests/test_campaign_cluster.py runs campaigns on a real local Dask cluster)."""
from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from conftest import SCENARIOS
from gcs_tools import campaign as cm
from gcs_tools import sweep
from gcs_tools.engine import FlightFailed, fly_inprocess, fly_to_memory
from gcs_tools.logread import read_log

CAMPAIGNS = SCENARIOS / "campaigns"

BASE = """
[campaign]
name = "t"
scenario = "fig5_4x"
{campaign}

[base]
scenario = {{ duration_s = 1.5 }}

[[axes]]
name = "ratio"
keys = ["plant.jx_kg_m2", "plant.jy_kg_m2"]
scale = [0.01, 0.01]
values = [1.0, 4.0]

[[axes]]
key = "firmware.params.ATT_MODE"
values = [0, 1]

{extra}

[[metrics]]
name = "overshoot"
metric = "overshoot_pct"
column = "roll_rad"
reference = 10.0
step_s = 0.5
unit = "deg"
t_s = [0.5, 1.5]
max = 20.0

[[metrics]]
metric = "rms"
column = "roll_rad - roll_ref_rad"
unit = "deg"
"""


def write(tmp_path: Path, campaign: str = "", extra: str = "", text: str | None = None) -> Path:
    f = tmp_path / "c.toml"
    f.write_text(BASE.format(campaign=campaign, extra=extra) if text is None else text)
    return f


# ---------------------------------------------------------------- the format

def test_a_campaign_expands_into_its_grid_with_repeats_in_a_fixed_order(tmp_path):
    c = cm.load(write(tmp_path, campaign="repeats = 3"))
    runs = list(cm.runs(c))
    assert c.points == 4 and c.total == len(runs) == 12
    assert [r.run_id for r in runs] == list(range(12))
    assert [r.values for r in runs[::3]] == [(1.0, 0), (1.0, 1), (4.0, 0), (4.0, 1)]     # the last axis fastest
    assert [r.seed for r in runs[:3]] == [0, 1, 2] and [r.repeat for r in runs[:3]] == [0, 1, 2]
    assert list(cm.runs(cm.load(c.path))) == runs                                       # deterministic
    assert cm.run_by_id(c, 7) == runs[7]
    data = cm.scenario_data(c, runs[7])
    assert data["plant"]["jx_kg_m2"] == data["plant"]["jy_kg_m2"] == pytest.approx(0.04)
    assert data["firmware"]["params"]["ATT_MODE"] == 0 and data["scenario"]["seed"] == 1
    assert "expect" not in data and data["scenario"]["duration_s"] == 1.5
    assert [n for n, _ in cm.columns(c)][4:8] == ["ratio", "ATT_MODE", "overshoot", "rms_roll_rad_minus_roll_ref_rad"]


def test_ranges_and_event_keys(tmp_path):
    extra = """
[[axes]]
name = "load_s"
key = "events.1.t_s"
range = { start = 0.2, stop = 0.6, step = 0.2 }

[[axes]]
name = "noise"
key = "sensors.gyro_noise_rad_s"
range = { start = 1e-4, stop = 1e-2, num = 3, log = true }
"""
    text = BASE.format(campaign="", extra=extra).replace(
        "[base]\n", "[base]\nevents = [{ t_s = 0.1, type = \"torque\", torque_nm = [0.1, 0.0, 0.0] }]\n")
    c = cm.load(write(tmp_path, text=text))
    axes = {a.name: a for a in c.axes}
    assert axes["load_s"].values == pytest.approx((0.2, 0.4, 0.6))
    assert axes["noise"].values == pytest.approx((1e-4, 1e-3, 1e-2))
    run = next(r for r in cm.runs(c) if r.values[2] == axes["load_s"].values[1])
    data = cm.scenario_data(c, run)
    assert data["events"][0]["t_s"] == pytest.approx(0.4) and data["events"][0]["torque_nm"] == [0.1, 0.0, 0.0]
    assert c.total == 2 * 2 * 3 * 3


@pytest.mark.parametrize("name", sorted(p.name for p in SCENARIOS.glob("*.toml")))
def test_toml_writer_round_trips_every_shipped_scenario(name):
    data = tomllib.loads((SCENARIOS / name).read_text())
    assert tomllib.loads(cm.dumps(data)) == data


def test_toml_writer_round_trips_odd_values():
    data = {"a": {"b": [1, 2.5, -0.0], "s": "quote \" and \\ and é", "inf": math.inf, "tiny": 1e-300},
            "arr": [{"t_s": 1.0, "params": {"REF_MODE": 0}}, {"t_s": 2.0, "command": "land", "x": {"y": 1}}],
            "key with space": 1}
    back = tomllib.loads(cm.dumps(data))
    assert back == data
    nan = tomllib.loads(cm.dumps({"v": math.nan}))["v"]
    assert math.isnan(nan)


# ---------------------------------------------------------------- random draws

def test_random_draws_are_a_function_of_seed_and_sample_and_follow_their_distribution(tmp_path):
    extra = """
[[random]]
key = "sensors.gyro_noise_rad_s"
distribution = "uniform"
low = 0.001
high = 0.005

[[random]]
key = "initial.roll_deg"
distribution = "normal"
mean = 2.0
std = 0.5
seed = 9

[[random]]
key = "events.1.motor"
distribution = "integers"
low = 1
high = 4
"""
    text = BASE.format(campaign="seed = 4\nsamples = 400", extra=extra).replace(
        "[base]\n", "[base]\nevents = [{ t_s = 1.0, type = \"motor_fault\", motor = 1, thrust_scale = 0.8 }]\n")
    c = cm.load(write(tmp_path, text=text))
    axes = [a for a in c.axes if a.random]
    assert [a.seed for a in axes] == [4, 9, 4]
    u = np.array([cm.draw(axes[0], s) for s in range(c.samples)])
    n = np.array([cm.draw(axes[1], s) for s in range(c.samples)])
    k = np.array([cm.draw(axes[2], s) for s in range(c.samples)])
    assert stats.kstest(u, stats.uniform(0.001, 0.004).cdf).pvalue > 1e-3
    assert stats.kstest(n, stats.norm(2.0, 0.5).cdf).pvalue > 1e-3
    assert set(k.tolist()) == {1, 2, 3, 4}
    # the same draws whatever the number of samples; another seed, other draws
    fewer = cm.load(write(tmp_path, text=text.replace("samples = 400", "samples = 10")))
    assert [cm.draw(fewer.axes[2], s) for s in range(10)] == u[:10].tolist()
    other = cm.load(write(tmp_path, text=text.replace("seed = 4", "seed = 5")))
    assert [cm.draw(other.axes[2], s) for s in range(10)] != u[:10].tolist()
    runs = list(cm.runs(c))
    assert c.total == 4 * 400 and runs[1].values[2:] == (u[1], n[1], k[1])
    assert cm.scenario_data(c, runs[1])["events"][0]["motor"] == k[1]


# ---------------------------------------------------------------- bad input

@pytest.mark.parametrize("campaign,extra,expected", [
    ("", '[[axes]]\nkey = "plant.jxx_kg_m2"\nvalues = [1.0]', ["axis 'jxx_kg_m2'", "unknown key 'jxx_kg_m2'"]),
    ("", '[[axes]]\nkey = "plant.mass_kg"\nvalues = [0.5, 500.0]', ["axis 'mass_kg' = 500.0", "mass_kg", "outside allowed range"]),
    ("", '[[axes]]\nkey = "firmware.params.MIAC_LAMBDA"\nvalues = [0.9, 1.5]',
     ["axis 'MIAC_LAMBDA' = 1.5", "MIAC_LAMBDA", "1.5"]),
    ("", '[[axes]]\nkey = "firmware.params.NO_SUCH"\nvalues = [1]', ["axis 'NO_SUCH'", "NO_SUCH"]),
    ("", '[[axes]]\nkey = "sensors.gyro_noise_rad_s"\nvalues = []', ["[axes #3]", "empty grid"]),
    ("", '[[axes]]\nkey = "sensors.gyro_noise_rad_s"\nrange = { start = 1.0, stop = 0.5, step = 0.1 }',
     ["[axes #3 range]", "empty grid"]),
    ("samples = 3", '[[random]]\nkey = "sensors.gyro_noise_rad_s"\ndistribution = "uniform"\nlow = 0.0\nhigh = 0.01',
     ["[random #1]", "without a seed"]),
    ("seed = 1", '[[random]]\nkey = "sensors.gyro_noise_rad_s"\ndistribution = "uniform"\nlow = 0.0\nhigh = 0.01',
     ["[campaign]", "samples"]),
    ("seed = 1\nsamples = 50", '[[random]]\nkey = "sensors.gyro_noise_rad_s"\ndistribution = "normal"\nmean = 0.0\nstd = 1.0',
     ["axis 'gyro_noise_rad_s'", "outside allowed range"]),        # a draw below 0
    ("", '[[random]]\nkey = "sensors.gyro_noise_rad_s"\ndistribution = "poisson"\nseed = 1', ["distribution = 'poisson'"]),
    ("", '[[axes]]\nkey = "events.1.t_s"\nvalues = [1.0]', ["events.1.t_s", "the base scenario has no events"]),
    ("", '[[axes]]\nkey = "plant.jx_kg_m2"\nvalues = [0.02]', ["already varied by axis 'ratio'"]),
    ("repeats = 2", '[[axes]]\nkey = "scenario.seed"\nvalues = [1, 2]', ["repeats = 2", "scenario.seed"]),
    ("speed = 3", "", ["[campaign] unknown key 'speed'"]),
    ("", "[[axes]]\nkey = \"plant.mass_kg\"\nvalue = [1.0]", ["[axes #3] unknown key 'value'"]),
    ("", "[[metrics]]\nmetric = \"rms\"\ncolumn = \"rol_rad\"\nunit = \"deg\"", ["[metrics #1]", "rol_rad", "roll_rad"]),
    ("", "[[metrics]]\nmetric = \"mean\"\ncolumn = \"roll_rad\"\nunit = \"deg\"\nt_s = [1.0, 9.0]",
     ["[metrics #1]", "t_s"]),
    ("", "[[metrics]]\nname = \"overshoot\"\nmetric = \"max\"\ncolumn = \"roll_rad\"\nunit = \"deg\"",
     ["'overshoot' is used twice"]),
])
def test_bad_campaigns_are_refused_before_anything_flies_naming_file_table_and_key(tmp_path, campaign, extra, expected):
    f = write(tmp_path, campaign, extra)
    with pytest.raises(cm.CampaignError) as exc:
        cm.load(f)
    msg = str(exc.value)
    assert str(f) in msg
    for part in expected:
        assert part in msg, msg


def test_a_missing_or_unknown_base_scenario_and_unknown_sections(tmp_path):
    for text, part in [('[campaign]\nname = "x"', "missing key 'scenario'"),
                       ('[campaign]\nscenario = "nope"', "no such file, nor a shipped scenario"),
                       ('[campaign]\nscenario = "fig4"\n[axis]\nkey = 1', "unknown section [axis]"),
                       ('[campaign]\nscenario = "fig4"\n[base]\nplant = { jx_kg_m2 = -1.0 }', "base scenario"),
                       ('[campaign]\nscenario = "fig4"\nname = "a b"', "name = 'a b'")]:
        with pytest.raises(cm.CampaignError, match=None) as exc:
            cm.load(write(tmp_path, text=text))
        assert part in str(exc.value), str(exc.value)


def test_the_shipped_campaigns_load():
    files = sorted(CAMPAIGNS.glob("*.toml"))
    assert files and cm.shipped() == [f.stem for f in files]           # by name, as package data
    assert cm.resolve("inertia_ratio") == CAMPAIGNS / "inertia_ratio.toml"
    for f in files:
        c = cm.load(f)
        assert c.total > 0 and c.metrics
    c = cm.load(CAMPAIGNS / "inertia_ratio.toml")
    ratio = next(a for a in c.axes if a.name == "inertia_ratio")
    assert min(ratio.values) == 0.5 and max(ratio.values) == 6.0 and ratio.keys == ("plant.jx_kg_m2", "plant.jy_kg_m2")
    assert next(a for a in c.axes if a.is_mode).values == (0, 1, 2, 3, 4) and c.repeats == 5   # every tilt law


def test_fig5_laws_flies_the_fig5_scenarios_with_each_law():
    """Each run of the shipped ``fig5_laws`` is fig5_1x, fig5_2x or fig5_4x with one tilt law: the same
    plant, firmware table (ATT_MODE added), duration and seed, so the same lockstep flight as
    ``quadsitl check fig5_* --laws all`` flies (docs/figures.md's table is its results)."""
    from sitl_plant import scenario

    c = cm.load(CAMPAIGNS / "fig5_laws.toml")
    seen = set()
    for run in cm.runs(c):
        ratio, mode = run.values
        data = cm.scenario_data(c, run)
        path = SCENARIOS / f"fig5_{ratio:g}x.toml"
        with open(path, "rb") as f:
            shipped = tomllib.load(f)
        assert data["plant"] == shipped["plant"]
        assert data["firmware"]["params"] == {**shipped["firmware"]["params"], "ATT_MODE": mode}
        assert set(data) - {"expect"} == set(shipped) - {"expect"}
        assert data["scenario"]["duration_s"] == shipped["scenario"]["duration_s"]
        assert run.seed == scenario.load(path).seed
        seen.add((ratio, mode))
    assert seen == {(r, m) for r in (1.0, 2.0, 4.0) for m in range(5)}


# ---------------------------------------------------------------- one run, the results store, progress

def test_memory_log_holds_what_read_log_reads_from_the_file(tmp_path):
    path = SCENARIOS / "flight.toml"
    summary, data = fly_to_memory(path, duration_s=6.0)
    log = tmp_path / "f.tlog"
    fly_inprocess(path, str(log), duration_s=6.0, progress_s=1000)
    disk = read_log(str(log))
    assert summary.samples == data.time_us.size == disk.time_us.size == 600
    assert np.array_equal(data.time_us, disk.time_us)
    assert data.columns.keys() == disk.columns.keys()
    for name in disk.columns:
        assert np.array_equal(data[name], disk[name], equal_nan=True), name
    assert data.statustexts == disk.statustexts and data.events == disk.events and len(disk.statustexts) >= 2


def test_a_flight_past_its_timeout_fails_with_the_reason():
    with pytest.raises(FlightFailed, match="timed out: still flying after 0.01 s"):
        fly_to_memory(SCENARIOS / "fig7.toml", timeout_s=0.01)


def test_a_run_the_firmware_refuses_is_a_row_with_its_error(tmp_path):
    c = cm.load(write(tmp_path))
    run = next(cm.runs(c))
    task = sweep.make_task(c, run)
    bad = {**task.scenario, "firmware": {"params": {"ATT_MODE": 7}}}      # past the campaign's validation
    row = sweep.run_task(task._replace(scenario=bad))
    assert not row["passed"] and "ATT_MODE" in row["error"] and all(math.isnan(v) for v in row["metrics"])
    good = sweep.run_task(task)
    assert good["error"] == "" and good["sim_s"] == 1.5 and all(math.isfinite(v) for v in good["metrics"])


def _rows(c, n):
    out = []
    for run in list(cm.runs(c))[:n]:
        r = sweep.result_row(sweep.make_task(c, run), [1.5 * run.run_id, math.nan], ["overshoot"] if run.point else [],
                             "", 0.25, 1.5, "w:1")
        out.append(sweep.flat_row(c, r))
    return out


def test_results_are_appended_to_csv_and_parquet_and_read_back_on_resume(tmp_path):
    import pyarrow.parquet as pq
    c = cm.load(write(tmp_path))
    out = tmp_path / "out"
    store = sweep.ResultStore(out, c, resume=False)
    rows = _rows(c, 4)
    for r in rows[:3]:
        assert store.append(r)
    assert not store.append(rows[0])                       # a run is recorded once
    store.close()
    table = pq.read_table(out / "results.parquet").to_pylist()
    assert len(table) == 3 and table[1]["overshoot"] == 1.5 and math.isnan(table[1]["rms_roll_rad_minus_roll_ref_rad"])
    assert table[2]["passed"] is False and table[0]["passed"] is True and table[2]["failed"] == "overshoot"
    # a second session without --resume is refused; one of another campaign too
    with pytest.raises(sweep.ResultsError, match="--resume"):
        sweep.ResultStore(out, c, resume=False)
    (tmp_path / "x").mkdir()
    other = cm.load(write(tmp_path / "x", campaign="repeats = 2"))
    with pytest.raises(sweep.ResultsError, match="another campaign"):
        sweep.ResultStore(out, other, resume=True)
    # a process killed while writing a row leaves half a line: dropped on resume, the others kept
    with open(out / "results.csv", "a") as f:
        f.write("3,1,0,0,1.0,1,4.5")
    store = sweep.ResultStore(out, c, resume=True)
    assert store.done == {0, 1, 2}
    assert {k: repr(v) for k, v in store.rows[1].items()} == {k: repr(v) for k, v in rows[1].items()}   # NaN as NaN
    assert store.append(rows[3])
    store.close()
    lines = (out / "results.csv").read_text().splitlines()
    assert len(lines) == 5 and lines[-1].startswith("3,") and "4.5" in lines[-1]
    assert [r["run_id"] for r in pq.read_table(out / "results.parquet").to_pylist()] == [0, 1, 2, 3]


def test_progress_line_shows_done_failed_rate_and_time_left():
    p = sweep.Progress(total=100, done=20, failed=1, now=0.0)     # 20 done before (resumed)
    for k in range(10):
        p.update(failed=k == 0)
    assert p.rate(5.0) == pytest.approx(2.0)
    line = p.line(5.0)
    assert "30/100 runs" in line and "2 failed" in line and "2.00 runs/s" in line and "35s left" in line
    assert line.startswith("[" + "#" * 7 + ".")
    assert "0.00 runs/s, ? left" in sweep.Progress(100, 0, 0, 0.0).line(0.0)        # nothing done yet
