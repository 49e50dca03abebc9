"""Campaign throughput on Dask (``quadsitl sweep``) against the in-process engine's single-run rate.

    python bench/campaign.py [--flights 16] [--duration 20] [--repeats 3] [--scenario default]

Each of the --repeats rounds measures, in this order (the baselines interleaved with the campaigns):
  * the in-process single-run rate: ``fly_inprocess`` (``quadsitl run --inprocess``, onboard log
    written) of the scenario for --duration simulated seconds, --flights // 2 times in this process;
  * the same flights as a campaign (``gcs_tools.sweep.sweep``: task, in-memory log, metrics, rows
    into CSV and Parquet) on a local cluster of 1 worker process, then of 2;
and prints the medians: flights per second and per hour per core, campaign per core / single run
(goal >= 0.9), 2 workers / 1 worker (goal >= 1.8 on 2 cores). Then, once:
  * the per-task overhead: a campaign of one-sample flights (the fixed cost of a run: its
    scenario file, the firmware's set-up, the metrics, the row) and a no-op Dask task through the
    same submission loop (the scheduler's and the client's share), per task;
  * the result size: pickled task and row, bytes per row in results.csv and results.parquet;
  * a paper estimate of a 100 000-flight campaign on N cores from these figures.
The clusters are started before and closed after their timing (start-up not counted), and
warmed up with one flight per worker.
"""
from __future__ import annotations

import argparse
import os
import pickle
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs_tools.cli import one_blas_thread  # noqa: E402
one_blas_thread()          # as quadsitl's commands run

from gcs_tools import campaign as cm  # noqa: E402
from gcs_tools import sweep  # noqa: E402
from gcs_tools.engine import fly_inprocess  # noqa: E402

CAMPAIGN = """
[campaign]
name = "bench"
scenario = "{scenario}"
repeats = {repeats}
timeout_s = 600.0

[base]
scenario = {{ duration_s = {duration} }}
sensors = {{ gyro_noise_rad_s = 0.002, attitude_noise_rad = 1e-4 }}

[[axes]]
name = "mode"
key = "firmware.params.ATT_MODE"
values = [1]

[[metrics]]
name = "rms_deg"
metric = "rms"
column = "roll_rad - roll_ref_rad"
unit = "deg"

[[metrics]]
name = "overshoot_pct"
metric = "overshoot_pct"
column = "roll_rad"
reference = "roll_ref_rad"
max = 20.0

[[metrics]]
name = "fallback"
metric = "max"
column = "fallback"
unit = "1"
max = 0.0
"""
PAPER_FLIGHTS = 100_000
PAPER_CORES = (2, 16, 64, 256, 1024)


def write_campaign(tmp: Path, name: str, scenario: str, duration: float, flights: int) -> cm.Campaign:
    f = tmp / f"{name}.toml"
    f.write_text(CAMPAIGN.format(scenario=scenario, duration=duration, repeats=flights))
    return cm.load(f)


def single_runs(c: cm.Campaign, tmp: Path, n: int) -> float:
    """Flights per second of fly_inprocess, one after the other in this process."""
    scenario = tmp / "single.toml"
    scenario.write_text(cm.dumps(cm.scenario_data(c, next(cm.runs(c)))))
    start = time.perf_counter()
    for _ in range(n):
        fly_inprocess(scenario, str(tmp / "single.tlog"), progress_s=1e9)
    return n / (time.perf_counter() - start)


def campaign_rate(c: cm.Campaign, client, tmp: Path, tag: str) -> tuple[float, Path]:
    """Flights per second of the whole campaign on ``client`` (first submission to last row)."""
    out = tmp / tag
    if out.exists():
        for f in out.iterdir():
            f.unlink()
    store = sweep.ResultStore(out, c, resume=False)
    s = sweep.sweep(c, client, store, progress_out=None)
    store.close()
    assert s.ran == c.total, s
    return c.total / s.wall_s, out


def start(workers: int):
    from distributed import Client
    cluster = sweep.local_cluster(workers)
    client = Client(cluster)
    client.run(lambda: __import__("gcs_tools.sweep"))
    return cluster, client


def warm(client, tmp: Path, scenario: str, workers: int) -> None:
    c = write_campaign(tmp, "warm", scenario, 1.0, 2 * workers)
    campaign_rate(c, client, tmp, "warm")


def noop(x: int) -> int:
    return x


def dask_overhead_ms(client, n: int = 400, limit: int = 0) -> float:
    """No-op tasks through the submission loop of gcs_tools.sweep, ``limit`` in flight (default:
    as many as the sweep hands out), per task: with few in flight the round trip's latency, with
    many the scheduler's and workers' throughput."""
    from distributed import as_completed
    limit = limit or max(sweep.IN_FLIGHT_MIN, sweep.IN_FLIGHT_PER_THREAD * sum(client.nthreads().values()))
    it = iter(range(n))
    queue = as_completed()
    t0 = time.perf_counter()
    for _ in range(limit):
        queue.add(client.submit(noop, next(it), pure=False))
    for fut in queue:
        fut.result()
        fut.release()
        k = next(it, None)
        if k is not None:
            queue.add(client.submit(noop, k, pure=False))
    return (time.perf_counter() - t0) / n * 1e3


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--flights", type=int, default=16, help="flights per campaign measurement")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per flight")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scenario", default="default")
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        c = write_campaign(tmp, "bench", args.scenario, args.duration, args.flights)
        print(f"{args.flights} flights of {args.scenario} for {args.duration:g} s (MIAC, noise, 3 metrics) per "
              f"measurement, {args.repeats} rounds, {cores} cores", flush=True)
        clusters = {w: start(w) for w in (1, 2)}
        single, one, two = [], [], []
        try:
            for w, (_, client) in clusters.items():
                warm(client, tmp, args.scenario, w)
            for k in range(args.repeats):
                single.append(single_runs(c, tmp, max(2, args.flights // 2)))
                one.append(campaign_rate(c, clusters[1][1], tmp, "one")[0])
                r2, out = campaign_rate(c, clusters[2][1], tmp, "two")
                two.append(r2)
                print(f"  round {k + 1}: single {single[-1]:.3f}/s, 1 worker {one[-1]:.3f}/s "
                      f"({one[-1] / single[-1]:.2f}x single), 2 workers {two[-1]:.3f}/s ({two[-1] / one[-1]:.2f}x 1 worker)",
                      flush=True)
            # fixed cost of a run: one-sample flights on 1 worker (the campaign's own machinery)
            tiny = write_campaign(tmp, "tiny", args.scenario, 0.01, 200)
            tiny_rate, _ = campaign_rate(tiny, clusters[1][1], tmp, "tiny")
            tiny_single = single_runs(tiny, tmp, 100)
            noop_ms = dask_overhead_ms(clusters[1][1])
            batch_ms = dask_overhead_ms(clusters[2][1], n=4000, limit=1000)
        finally:
            for cluster, client in clusters.values():
                client.close()
                cluster.close()
        task = sweep.make_task(c, next(cm.runs(c)))
        row = sweep.run_task(task)
        rows = args.flights
        csv_b = (out / sweep.RESULTS_CSV).stat().st_size / rows
        pq_b = (out / sweep.RESULTS_PARQUET).stat().st_size / rows
    s, o, t = statistics.median(single), statistics.median(one), statistics.median(two)
    flight_s = 1.0 / s
    per_task_ms = 1e3 / tiny_rate
    print(f"\nmedians of {args.repeats} rounds (min..max)")
    print(f"  in-process single runs: {s:.3f} flights/s = {s * 3600:.0f} flights/h on one core "
          f"({min(single):.3f}..{max(single):.3f}); {flight_s:.3f} s per {args.duration:g} s flight, RTF {args.duration * s:.1f}x")
    print(f"  campaign, 1 worker:     {o:.3f} flights/s ({min(one):.3f}..{max(one):.3f}); "
          f"per core / single run = {o / s:.2f} (goal >= 0.9)")
    print(f"  campaign, 2 workers:    {t:.3f} flights/s ({min(two):.3f}..{max(two):.3f}); "
          f"{t / 2 * 3600:.0f} flights/h per core; 2 workers / 1 worker = {t / o:.2f} (goal >= 1.8)")
    own_ms = per_task_ms - 1e3 / tiny_single
    print(f"  per-task overhead: a one-sample run takes {per_task_ms:.1f} ms in a campaign on 1 worker, "
          f"{1e3 / tiny_single:.1f} ms as a single run here (scenario read, firmware set-up): the campaign's own "
          f"cost {own_ms:.1f} ms per run = {own_ms / 1e3 / flight_s * 100:.1f} % of a {args.duration:g} s flight")
    print(f"  Dask alone: a no-op task {noop_ms:.2f} ms per task with the sweep's {sweep.IN_FLIGHT_PER_THREAD} "
          f"per thread in flight (latency), {batch_ms:.3f} ms per task with 1000 in flight on 2 workers (throughput)")
    print(f"  result size: task {len(pickle.dumps(task))} B pickled, row {len(pickle.dumps(row))} B pickled; "
          f"{csv_b:.0f} B per row in results.csv, {pq_b:.0f} B per row in results.parquet (at {rows} rows)")
    per_core = o                      # flights/s a core gives inside a campaign
    core_h = PAPER_FLIGHTS / per_core / 3600
    print(f"  paper: {PAPER_FLIGHTS} flights of {args.duration:g} s = {core_h:.0f} core-hours at the 1-worker rate; "
          f"results {PAPER_FLIGHTS * csv_b / 1e6:.0f} MB CSV, Parquet smaller (columnar, compressed)")
    sched_s = PAPER_FLIGHTS * batch_ms / 1e3
    for n in PAPER_CORES:
        wall = max(PAPER_FLIGHTS / (n * per_core), sched_s)
        print(f"    {n:5d} cores: {wall / 3600:7.2f} h" + ("  (bounded by the scheduler's per-task cost)"
                                                          if wall == sched_s else ""))
    print(f"    one scheduler passes a task in about {batch_ms:.3f} ms here (an upper bound: client, scheduler and "
          f"workers share these {cores} cores), so it is not the bound below {1e3 / batch_ms / per_core:.0f} cores "
          f"busy on {args.duration:g} s flights")
    return 0


if __name__ == "__main__":
    sys.exit(main())
