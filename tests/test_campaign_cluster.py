"""quadsitl sweep on a real local Dask cluster (two worker processes, loopback): one row per run,
the same numbers as flying the runs here, resume, rerun, a worker killed mid-campaign, a run that
times out, an unreachable scheduler, and the plots. The cluster is closed at the end."""
from __future__ import annotations

import io
import math
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from conftest import ROOT, ensure_stopped
from gcs_tools import campaign as cm
from gcs_tools import cli
from gcs_tools import sweep
from gcs_tools import sweep_plot
from sitl_plant import scenario as scenario_mod

CAMPAIGN = """
[campaign]
name = "{name}"
scenario = "fig5_4x"
repeats = {repeats}
{campaign}

[base]
scenario = {{ duration_s = {duration} }}
sensors = {{ gyro_noise_rad_s = 0.002 }}

[[axes]]
name = "ratio"
keys = ["plant.jx_kg_m2", "plant.jy_kg_m2"]
scale = [0.01, 0.01]
values = {ratios}

[[axes]]
name = "mode"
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
t_s = [0.5, {duration}]
max = 10.0

[[metrics]]
name = "rms_deg"
metric = "rms"
column = "roll_rad - roll_ref_rad"
unit = "deg"
"""


def campaign(tmp_path, name="c", repeats=2, duration=1.5, ratios="[1.0, 4.0]", extra="", more=""):
    f = tmp_path / f"{name}.toml"
    f.write_text(CAMPAIGN.format(name=name, repeats=repeats, duration=duration, ratios=ratios, extra=extra,
                                 campaign=more))
    return cm.load(f)


@pytest.fixture(scope="module")
def client():
    from distributed import Client
    cluster = sweep.local_cluster(2)
    c = Client(cluster)
    try:
        yield c
    finally:
        c.close()
        cluster.close()


def run_here(c: cm.Campaign, run: cm.Run) -> list[float]:
    """The run flown in this process, outside the cluster."""
    return sweep.run_task(sweep.make_task(c, run))["metrics"]


def same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def table(out):
    return pq.read_table(out / "results.parquet").to_pylist()


def test_a_campaign_gives_one_row_per_run_the_numbers_of_flying_it_here_and_resumes(client, tmp_path):
    c = campaign(tmp_path)
    out = tmp_path / "out"
    store = sweep.ResultStore(out, c, resume=False)
    shown = io.StringIO()
    s = sweep.sweep(c, client, store, progress_out=shown)
    store.close()
    rows = table(out)
    assert s.total == s.done == s.ran == 8 and sorted(r["run_id"] for r in rows) == list(range(8))
    assert len({r["worker"] for r in rows}) == 2                        # both worker processes flew
    assert "8/8 runs" in shown.getvalue()
    for run, row in zip(cm.runs(c), rows):
        assert (row["ratio"], row["mode"], row["seed"]) == (run.values[0], run.values[1], run.seed)
        here = run_here(c, run)
        assert all(same(a, row[m.name]) for a, m in zip(here, c.metrics)), (run, here, row)
        assert row["error"] == "" and row["sim_s"] == 1.5
        assert row["passed"] == (row["overshoot"] <= 10.0) and (row["failed"] == "") == row["passed"]
    # the fixed law at 4x the design inertia overshoots; MIAC, having adapted, much less
    by = {(r["ratio"], r["mode"]): r["overshoot"] for r in rows}
    assert by[(4.0, 0)] > 2 * by[(1.0, 0)]

    # --rerun: the log of one run, read back from the file, gives the recorded numbers
    assert sweep.rerun(c, 5, out) == 0
    assert (out / "runs" / "run-5.tlog").stat().st_size > 10_000
    assert scenario_mod.load(out / "runs" / "run-5.toml").plant.jx_kg_m2 == pytest.approx(0.04)  # run 5: 4x, fixed
    # resume after an interruption: only the missing runs fly, none twice
    lines = (out / "results.csv").read_text().splitlines(keepends=True)
    (out / "results.csv").write_text("".join(lines[:4]) + lines[4][:10])           # 3 rows and half of one
    store = sweep.ResultStore(out, c, resume=True)
    assert store.done == {int(line.split(",")[0]) for line in lines[1:4]}
    s = sweep.sweep(c, client, store, progress_out=None)
    store.close()
    again = table(out)
    assert s.ran == 5 and s.done == 8 and len(again) == 8
    assert [{k: repr(v) for k, v in r.items() if k not in ("wall_s", "worker")} for r in again] == \
           [{k: repr(v) for k, v in r.items() if k not in ("wall_s", "worker")} for r in rows]
    assert len((out / "results.csv").read_text().splitlines()) == 9


def test_a_worker_killed_mid_campaign_loses_no_run_and_counts_none_twice(client, tmp_path):
    c = campaign(tmp_path, name="kill", duration=6.0, ratios="[1.0, 2.0, 4.0]")
    out = tmp_path / "out"
    store = sweep.ResultStore(out, c, resume=False)
    before = client.run(os.getpid)
    killed: dict[str, object] = {}

    def kill_one(row):
        if killed:
            return
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:          # a worker that is flying a run now
            busy = {w: keys for w, keys in client.processing().items() if keys}
            if busy:
                worker, keys = next(iter(busy.items()))
                killed.update(worker=worker, pid=before[worker], keys=list(keys))
                os.kill(before[worker], signal.SIGKILL)
                return
            time.sleep(0.01)

    s = sweep.sweep(c, client, store, progress_out=None, on_row=kill_one)
    store.close()
    rows = table(out)
    assert killed, "no worker was busy to be killed"
    assert s.done == s.ran == c.total == 12
    assert sorted(r["run_id"] for r in rows) == list(range(12))                  # none lost, none twice
    assert len((out / "results.csv").read_text().splitlines()) == 13
    assert all(r["error"] == "" for r in rows)
    lost = {int(k.rsplit("-", 1)[1]) for k in killed["keys"]}
    assert lost and all(f":{killed['pid']}" not in r["worker"] for r in rows if r["run_id"] in lost)
    for run, row in zip(cm.runs(c), rows):                                         # flown again, the same
        assert all(same(a, row[m.name]) for a, m in zip(run_here(c, run), c.metrics))
    deadline = time.monotonic() + 30.0                          # the nanny brought the worker back
    while len(client.nthreads()) < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    assert len(client.nthreads()) == 2 and killed["pid"] not in client.run(os.getpid).values()


RUN_TIMEOUT_S = 5.0     # the short run (1.5 s simulated, ~0.1 s idle) ends within it on a machine 30x slower;
LONG_FLIGHT_S = 1e5     # the long one cannot (it would need 20 000x real time)


@pytest.mark.realtime
def test_a_run_that_times_out_is_a_row_with_its_error_and_the_campaign_goes_on(client, tmp_path):
    extra = f'[[axes]]\nname = "length_s"\nkey = "scenario.duration_s"\nvalues = [1.5, {LONG_FLIGHT_S}]'
    c = campaign(tmp_path, name="slow", repeats=1, ratios="[1.0]", extra=extra, more=f"timeout_s = {RUN_TIMEOUT_S}")
    out = tmp_path / "out"
    store = sweep.ResultStore(out, c, resume=False)
    s = sweep.sweep(c, client, store, progress_out=None)
    store.close()
    rows = table(out)
    assert s.done == 4 and s.failed >= 2
    for r in rows:
        if r["length_s"] == LONG_FLIGHT_S:
            assert f"timed out: still flying after {RUN_TIMEOUT_S:g} s" in r["error"] and not r["passed"]
            assert math.isnan(r["overshoot"]) and r["wall_s"] < 30.0
        else:
            assert r["error"] == "" and math.isfinite(r["overshoot"])


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_or_a_bad_campaign_is_refused_before_any_run(tmp_path, capsys):
    c = campaign(tmp_path)
    out = tmp_path / "out"
    rc = cli.main(["sweep", c.path, "--out", str(out), "--address", f"tcp://127.0.0.1:{_closed_port()}",
                   "--connect-timeout", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and "cannot reach a Dask scheduler" in err and not out.exists()
    bad = tmp_path / "bad.toml"
    bad.write_text(open(c.path).read().replace("values = [0, 1]", "values = [0, 5]"))
    assert cli.main(["sweep", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "ATT_MODE" in err and str(bad) in err and not out.exists()


def test_sweep_plot_draws_lines_heat_maps_and_success_maps(client, tmp_path):
    extra = '[[axes]]\nname = "noise"\nkey = "sensors.attitude_noise_rad"\nvalues = [0.0, 0.001]'
    c = campaign(tmp_path, name="plots", repeats=1, ratios="[1.0, 4.0]", extra=extra)
    out = tmp_path / "out"
    store = sweep.ResultStore(out, c, resume=False)
    sweep.sweep(c, client, store, progress_out=None)
    store.close()
    files = sweep_plot.plot(out)
    names = {f.name for f in files}
    assert {"overshoot_vs_ratio.png", "rms_deg_vs_noise.png", "heat_overshoot_ratio_x_noise.png",
            "success_ratio_x_noise.png"} <= names
    for f in files:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 5000


def test_plot_aggregates_match_numpy():
    rng = np.random.default_rng(1)
    x = rng.choice([0.5, 1.0, 2.0], size=300)
    y = rng.normal(size=300)
    y[::17] = math.nan
    lv = sweep_plot.levels("x", x)
    assert lv.labels == ["0.5", "1", "2"]
    med, lo, hi = sweep_plot.spread(lv.level, 3, y)
    for i, v in enumerate([0.5, 1.0, 2.0]):
        sel = y[(x == v) & np.isfinite(y)]
        assert med[i] == np.median(sel) and (lo[i], hi[i]) == tuple(np.percentile(sel, [10, 90]))
    z = rng.uniform(size=300)                                         # a random axis: 8 bins of equal counts
    lz = sweep_plot.levels("z", z)
    counts = np.bincount(lz.level, minlength=8)
    assert len(lz.labels) == 8 and counts.min() >= 300 // 8 - 1 and counts.max() <= 300 // 8 + 2
    g = sweep_plot.grid(lv.level, 3, lz.level, 8, y)
    assert g.shape == (8, 3)
    cell = y[(x == 2.0) & (lz.level == 4) & np.isfinite(y)]
    assert g[4, 2] == np.median(cell)
    passed = (y > 0).astype(float)
    rate = sweep_plot.grid(lv.level, 3, np.zeros(300, dtype=np.int64), 1, passed, "mean")
    assert rate[0, 1] == np.mean(passed[x == 1.0])


# ---------------------------------------------------------------- interrupted campaigns, as a user runs them

def _sweep_cmd(c: cm.Campaign, out, *extra: str) -> list[str]:
    return [sys.executable, "-m", "gcs_tools.cli", "sweep", c.path, "--out", str(out), *extra]


HANG_S = 600.0      # a guard against a hang, not a bound: a loaded machine may take minutes where an idle one takes seconds


def _wait_rows(out, n: int, proc: subprocess.Popen, timeout_s: float = HANG_S) -> None:
    """Until results.csv has ``n`` rows (or ``proc`` ended)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        f = out / "results.csv"
        if f.exists() and len(f.read_text().splitlines()) > n:
            return
        time.sleep(0.05)
    raise AssertionError(f"no {n} rows in {out} (exit {proc.poll()})")


def _wait_listening(port: int, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + HANG_S
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
            return
        except OSError:
            time.sleep(0.1)
    raise AssertionError(f"the scheduler never listened on {port} (exit {proc.poll()})")


def _resume_completes(c: cm.Campaign, out, expected_here: int | None = None) -> None:
    before = {line.split(",")[0] for line in (out / "results.csv").read_text().splitlines()[1:]}
    res = subprocess.run(_sweep_cmd(c, out, "--resume", "--workers", "2"), capture_output=True, text=True,
                         timeout=HANG_S, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-3000:]
    rows = table(out)
    assert sorted(r["run_id"] for r in rows) == list(range(c.total))                   # none lost, none twice
    assert f"{c.total - len(before)} flown now" in res.stderr
    for run, row in zip(cm.runs(c), rows):
        if run.run_id % 4 == 0:                                                    # a sample flown here too
            assert all(same(a, row[m.name]) for a, m in zip(run_here(c, run), c.metrics))
    assert len((out / "results.csv").read_text().splitlines()) == c.total + 1


def test_ctrl_c_stops_the_campaign_and_resume_runs_only_what_is_missing(tmp_path):
    c = campaign(tmp_path, name="intr", duration=4.0, ratios="[1.0, 2.0, 3.0, 4.0]", repeats=3)
    out = tmp_path / "out"
    proc = subprocess.Popen(_sweep_cmd(c, out, "--workers", "2"), cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _wait_rows(out, 3, proc)
        os.killpg(proc.pid, signal.SIGINT)          # Ctrl-C on a terminal: the whole group, workers too
        _, err = proc.communicate(timeout=HANG_S)
    finally:
        ensure_stopped(proc)
    assert proc.returncode == 130, err[-3000:]
    assert "interrupted" in err and "--resume" in err
    n = len((out / "results.csv").read_text().splitlines()) - 1
    assert 3 <= n < c.total
    _resume_completes(c, out)


def test_a_killed_scheduler_ends_the_campaign_and_resume_finishes_it(tmp_path):
    c = campaign(tmp_path, name="sched", duration=4.0, ratios="[1.0, 2.0, 3.0, 4.0]", repeats=3)
    out = tmp_path / "out"
    port = _closed_port()
    address = f"tcp://127.0.0.1:{port}"
    scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                  "--port", str(port), "--no-dashboard", "--dashboard-address", "127.0.0.1:0"],
                                 cwd=ROOT,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_listening(port, scheduler)     # the workers' --death-timeout counts from their start: the scheduler first
    workers = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", "2",
                                "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard",
                                "--dashboard-address", "127.0.0.1:0", "--death-timeout", "5"], cwd=ROOT,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    proc = None
    try:
        proc = subprocess.Popen(_sweep_cmd(c, out, "--address", address, "--connect-timeout", str(HANG_S)), cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _wait_rows(out, 3, proc)
        scheduler.kill()
        scheduler.wait()
        _, err = proc.communicate(timeout=HANG_S)
        assert proc.returncode == 3, err[-3000:]
        assert "cluster was lost" in err and "--resume" in err
        workers.wait(timeout=HANG_S)                  # the workers give up on their scheduler (--death-timeout)
    finally:
        for p in (proc, scheduler):
            if p is not None:
                ensure_stopped(p)
        if workers.poll() is None:
            os.killpg(workers.pid, signal.SIGKILL)
            workers.wait()
    _resume_completes(c, out)
