"""Shared fixtures: run scenarios through the real processes (lockstep, free loopback ports)."""
from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import os
import subprocess
import sys
from pathlib import Path
from typing import Sequence

import pytest

from gcs_tools.cli import one_blas_thread

one_blas_thread()          # as every quadsitl command runs (before numpy loads here)

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "sitl_plant" / "scenarios"      # the shipped scenarios (package data)


# The longest tests and shared-flight modules (seconds on a quiet 2-core machine), started first under
# pytest-xdist so that no worker is left running one of them alone at the end (longest-first scheduling):
# a module's rank, never its result, depends on this list.
LONG_FIRST = ("test_stateful_gcs", "test_rotorpy_flight", "test_compiled", "test_gcs", "test_dronekit",
              "test_check", "test_zenoh", "test_log_download", "test_stock_clients", "test_campaign_cluster",
              "test_flight_phases", "test_landing", "test_signing", "test_mavlink_wire", "test_estimation_flight")


def pytest_configure(config) -> None:
    if hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False      # xdist's own order (by test count): ours below instead


def pytest_collection_modifyitems(config, items) -> None:
    """Under pytest-xdist (``--dist loadgroup``, the README's command): the tests of a module that share a
    module-scoped fixture (a flight, a build, a cluster) go to one worker, so that it is made once; the
    other tests are spread over the workers one by one. The LONG_FIRST modules first, then the other
    shared-fixture modules (more tests first), then the rest in collection order. The same order on every
    worker (xdist checks it)."""
    grouped: dict[str, int] = {}
    for item in items:
        fixtures = getattr(item, "_fixtureinfo", None)
        defs = fixtures.name2fixturedefs.values() if fixtures is not None else ()
        if any(d[-1].scope == "module" for d in defs if d):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
            grouped[item.module.__name__] = grouped.get(item.module.__name__, 0) + 1

    def rank(item) -> tuple[int, int]:
        module = item.module.__name__
        if module in LONG_FIRST:
            return (0, LONG_FIRST.index(module))
        return (1, -grouped[module]) if module in grouped else (2, 0)

    items.sort(key=rank)


def ensure_stopped(*procs: subprocess.Popen) -> None:
    """Kill and reap any of ``procs`` still running (tests leave nothing behind)."""
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def run_sitl(scenario: str | Path, log: Path, *extra: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    """``quadsitl run`` as a user would start it; returns the finished process (output captured)."""
    cmd = [sys.executable, "-m", "gcs_tools.cli", "run", str(scenario), "--log", str(log), "--progress-s", "1000", *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT)


@pytest.fixture(scope="session")
def flown(tmp_path_factory):
    """Fly a shipped scenario once per test run; returns its log path. Under pytest-xdist the workers
    share the flights (a directory of the run's base, a file lock per flight): the one that needs a
    flight first flies it, the others read its log."""
    cache: dict[tuple, Path] = {}
    worker_base = tmp_path_factory.getbasetemp()
    shared = worker_base.parent if os.environ.get("PYTEST_XDIST_WORKER") else worker_base
    base = shared / "flights"
    base.mkdir(exist_ok=True)

    def fly(name: str, *extra: str) -> Path:
        key = (name, extra)
        if key not in cache:
            stem = f"{name}-{hashlib.sha256(repr(extra).encode()).hexdigest()[:12]}"
            log, done = base / f"{stem}.tlog", base / f"{stem}.safe"
            with open(base / f"{stem}.lock", "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                if not done.exists():
                    res = run_sitl(SCENARIOS / f"{name}.toml", log, "--no-expect", *extra)   # judged by the tests
                    assert res.returncode == 0, f"run {name} failed:\n{res.stderr[-3000:]}"
                    from gcs_tools.logread import read_log
                    assert_safe(SCENARIOS / f"{name}.toml", read_log(str(log)), extra)   # every test flight is safe
                    done.touch()
            cache[key] = log
        return cache[key]

    return fly


def safety_config(scenario_file: Path, extra: Sequence[str] = ()):
    """The safety monitor's config of a flight of ``scenario_file`` with the command line's ``extra``
    (its ``--param NAME=VALUE`` count)."""
    from gcs_tools import safety
    from sitl_plant import scenario

    sc = scenario.load(scenario_file)
    params = {k.strip().upper(): float(v) for flag, item in zip(extra, extra[1:]) if flag == "--param"
              for k, v in [item.split("=", 1)]}
    if params:
        firmware = dict(sc.firmware)
        firmware["params"] = {**firmware.get("params", {}), **params}
        sc = dataclasses.replace(sc, firmware=firmware)
    return safety.config_for(sc)


def assert_safe(scenario_file: Path, data, extra: Sequence[str] = ()) -> None:
    """The flight-safety monitor (gcs_tools.safety) finds nothing in the flight's log contents ``data``."""
    from gcs_tools import safety

    violations = safety.monitor(data, safety_config(scenario_file, extra))
    assert not violations, f"{scenario_file.name}: safety violations:\n" + "\n".join(
        f"{v.invariant}: {v}" for v in violations)


def monitor_violations(scenario_file: Path, only: Sequence[str] | None = None, params: Sequence[str] = ()):
    """Fly ``scenario_file`` in process (log in memory) and return the safety monitor's violations."""
    from gcs_tools import engine, safety

    _, data = engine.fly_to_memory(scenario_file, params)
    extra = [a for p in params for a in ("--param", p)]
    return safety.monitor(data, safety_config(scenario_file, extra), only)


def judge_shipped(name: str, log: Path):
    """The shipped scenario's [[expect]] tables and the built-in safety invariants evaluated on ``log``
    (the engine ``quadsitl check`` uses); prints the results and asserts every one passed. Returns the report."""
    from gcs_tools import expectations, report
    from sitl_plant import scenario

    sc = scenario.load(SCENARIOS / f"{name}.toml")
    rep = report.assess(sc, expectations.for_scenario(sc), log)
    print(report.table([rep]))
    assert rep.results and rep.passed, report.table([rep])
    return rep
