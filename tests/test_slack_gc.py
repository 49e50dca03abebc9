"""simlink.slack_gc: the cyclic collector runs in the loop's slack time, never inside a step."""
import gc
import weakref
from pathlib import Path

import pytest

from simlink import process, slack_gc

SCENARIOS = Path(__file__).resolve().parents[1] / "sitl_plant" / "scenarios"


class Node:
    me: object = None


@pytest.fixture
def gc_restored():
    gc.collect()            # counts from 0, and no garbage of earlier tests freed during this one
    yield
    gc.unfreeze()
    gc.set_threshold(700, 10, 10)
    gc.enable()


def test_due_collects_generation_0_at_the_threshold_and_generation_1_every_tenth_time():
    t = slack_gc.GEN0_THRESHOLD
    assert slack_gc.due((t - 1, 0, 0)) is None
    assert slack_gc.due((t, 0, 0)) == 0
    assert slack_gc.due((t, slack_gc.GEN1_EVERY - 2, 3)) == 0
    assert slack_gc.due((t, slack_gc.GEN1_EVERY - 1, 3)) == 1
    assert slack_gc.due((10 * t, 0, 0)) == 0


def test_the_collector_finds_a_cycle_and_freezes_what_outlives_generation_1(monkeypatch, gc_restored):
    monkeypatch.setattr(slack_gc, "GEN0_THRESHOLD", 100)
    slack_gc.start()
    assert not gc.isenabled()
    c = slack_gc.SlackCollector()
    kept: list = []
    frozen0 = gc.get_freeze_count()
    cycles = []
    for k in range(slack_gc.GEN1_EVERY):
        a = Node()
        a.me = a                           # a cycle: only the cyclic collector frees it
        cycles.append(weakref.ref(a))
        del a
        kept.extend([k] for _ in range(150))    # net allocations past the threshold
        c.collect()
    assert all(ref() is None for ref in cycles)
    r = c.report()
    assert r["gc_gen0_passes"] == slack_gc.GEN1_EVERY - 1 and r["gc_gen1_passes"] == 1
    assert gc.get_freeze_count() >= frozen0 + len(kept)        # the survivors are frozen
    assert r["gc_us_max"] > 0
    slack_gc.stop()
    assert gc.isenabled() and gc.get_threshold()[0] == process.GC_THRESHOLDS[0]


def test_no_collection_runs_inside_a_firmware_step(monkeypatch, tmp_path, gc_restored):
    """Allocations cross the collector's threshold many times in a flight; every pass runs between
    the steps (after the answer), none inside ``Autopilot.step``."""
    from gcs_tools.engine import InProcessFlight
    monkeypatch.setattr(process, "GC_THRESHOLDS", (300, 20, 20))     # collect often
    monkeypatch.setattr(slack_gc, "GEN0_THRESHOLD", 300, raising=False)
    flight = InProcessFlight(SCENARIOS / "fig4.toml", str(tmp_path / "g.tlog"), duration_s=10.0, progress_s=1e9)
    inside = [False]
    passes = {"inside": 0, "outside": 0}
    step = flight.fw.ap.step

    def timed_step(sample):
        inside[0] = True
        try:
            return step(sample)
        finally:
            inside[0] = False

    def watch(phase, info):
        if phase == "start":
            passes["inside" if inside[0] else "outside"] += 1

    monkeypatch.setattr(flight.fw.ap, "step", timed_step)
    gc.callbacks.append(watch)
    try:
        flight.run()
    finally:
        gc.callbacks.remove(watch)
    assert passes["outside"] >= 3, passes
    assert passes["inside"] == 0, passes
