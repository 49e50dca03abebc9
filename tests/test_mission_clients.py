"""Stock clients fly missions over the real GCS links: MAVSDK-Python's mission plugin (its own
mission: upload, download, start from the ground, pause and resume, RTL after the mission, clear),
MAVProxy (wp load / list / set / clear, MISSION_START, a refused file), and ``quadsitl mission``
with a QGroundControl plan. Each test starts its own ``quadsitl up`` on free loopback ports."""
import math
import subprocess
import sys

import pytest

from conftest import ROOT, SCENARIOS
from gcs_fixtures import run_mavsdk_flow, start_vehicle
from test_stock_clients import Console

M_PER_DEG_LAT = 111_320.0


@pytest.mark.realtime
@pytest.mark.waits
def test_mavsdk_uploads_downloads_flies_pauses_resumes_and_returns():
    r = run_mavsdk_flow("mission", timeout=240)
    for up, down in zip(r["uploaded"], r["downloaded"], strict=True):
        assert down[0] == pytest.approx(up[0], abs=1e-7) and down[1] == pytest.approx(up[1], abs=1e-7)
        assert down[2:] == up[2:]                              # altitude and speed (DO_CHANGE_SPEED) back
    assert r["rtl_after_mission"] is True and r["progress_total"] == 3
    assert r["mode_started"] == "MISSION" and r["mode_paused"] == "HOLD"
    assert r["moved_while_paused_m"] < 3.0                     # held (braking only)
    assert r["progress_seen"][-1] == 3 and r["finished"] is True
    assert r["mode_after_mission"] == "RETURN_TO_LAUNCH" and r["landed_from_home_m"] < 1.0
    assert r["after_clear"] == 0


def wpl(path, rows) -> None:
    lines = ["QGC WPL 110"] + [" ".join(str(v) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")


def north(m: float) -> float:
    return round(47.397742 + m / M_PER_DEG_LAT, 7)


def east(m: float) -> float:
    return round(8.545594 + m / (M_PER_DEG_LAT * math.cos(math.radians(47.397742))), 7)


@pytest.mark.realtime
@pytest.mark.waits
def test_mavproxy_loads_lists_sets_starts_and_clears_a_mission_and_refuses_a_bad_file(tmp_path):
    v = start_vehicle(SCENARIOS / "hover.toml", tmp_path, "--realtime", "--param", "COM_DISARM_LAND=0.5")
    con = Console(v.gcs_url, tmp_path)
    try:
        con.expect("Detected vehicle 1:1")
        con.expect("STABILIZED")
        good, bad = tmp_path / "square.txt", tmp_path / "high.txt"
        wpl(good, [(0, 1, 3, 22, 0, 0, 0, 0, north(0), east(0), 4, 1),
                   (1, 0, 3, 16, 0, 0, 0, 0, north(8), east(0), 4, 1),
                   (2, 0, 3, 16, 0, 0, 0, 0, north(8), east(8), 4, 1),
                   (3, 0, 3, 21, 0, 0, 0, 0, north(0), east(0), 0, 1)])
        wpl(bad, [(0, 1, 3, 22, 0, 0, 0, 0, north(0), east(0), 4, 1),
                  (1, 0, 3, 16, 0, 0, 0, 0, north(8), east(0), 600, 1)])
        con.send(f"wp load {good}")
        con.expect("Got MISSION_ACK: TYPE_MISSION: ACCEPTED")
        con.send("wp list")
        assert "Requesting 4 waypoints" in con.expect("Requesting")
        assert con.expect("16 3 47.39781").split()[4] == "4.000000"
        con.expect("Saved 4 waypoints")
        con.send("wp set 1")
        con.expect("mission: current item 1")
        con.send(f"wp load {bad}")                             # refused with its reason, the old one kept
        con.expect("Got MISSION_ACK: TYPE_MISSION: INVALID_PARAM7")
        con.expect("outside [0.5, 500] m")
        con.send("long MAV_CMD_MISSION_START 0 0")             # arms, flies from item 0 (PX4)
        con.expect("mission started at item 0 of 4", timeout=10)
        for k in (0, 1, 2):
            con.expect(f"mission: item {k} (", timeout=40)
        con.expect("mission finished, landed", timeout=60)
        con.expect("auto-disarm", timeout=10)
        con.send("wp clear")
        con.expect("Got MISSION_ACK: TYPE_MISSION: ACCEPTED")
        con.send("wp list")
        con.expect("Requesting 0 waypoints")
    finally:
        con.close()
        v.stop()


def quadsitl(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "gcs_tools.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def test_quadsitl_mission_uploads_a_plan_downloads_it_refuses_a_bad_one_and_clears(tmp_path):
    import json
    v = start_vehicle(SCENARIOS / "hover.toml", tmp_path)
    try:
        url = ("--url", v.gcs_url)
        plan = ROOT / "tests" / "data" / "loop_rally.plan"
        r = quadsitl("mission", "upload", str(plan), *url)
        assert r.returncode == 0, r.stderr
        assert r.stdout.splitlines() == ["mission: 6 items uploaded", "fence: 5 items uploaded",
                                         "rally: 1 items uploaded"]
        saved = tmp_path / "back.plan"
        r = quadsitl("mission", "download", "-o", str(saved), *url)
        assert r.returncode == 0 and "DO_JUMP 2, 1" in r.stdout
        again = json.loads(saved.read_text())
        original = json.loads(plan.read_text())
        assert [i["command"] for i in again["mission"]["items"]] == [i["command"] for i in original["mission"]["items"]]
        assert again["mission"]["items"][4]["params"][0] == original["mission"]["items"][4]["params"][0]  # doJumpId
        assert again["rallyPoints"]["points"] == original["rallyPoints"]["points"]
        broken = json.loads(plan.read_text())
        broken["mission"]["items"][2]["frame"] = 1                       # MAV_FRAME_LOCAL_NED
        bad = tmp_path / "bad.plan"
        bad.write_text(json.dumps(broken))
        r = quadsitl("mission", "upload", str(bad), *url)
        assert r.returncode == 1
        assert "mission: refused, MAV_MISSION_UNSUPPORTED_FRAME: mission item 2 (NAV_WAYPOINT): frame 1" in r.stdout
        r = quadsitl("mission", "download", *url)
        assert "mission: 6 items" in r.stdout                             # the refused upload changed nothing
        not_json = tmp_path / "x.plan"
        not_json.write_text("{")
        r = quadsitl("mission", "upload", str(not_json), *url)
        assert r.returncode == 2 and "not a QGroundControl plan" in r.stderr
        assert quadsitl("mission", "clear", *url).stdout.strip() == "clear: MAV_MISSION_ACCEPTED"
        r = quadsitl("mission", "download", *url)
        assert "mission: 0 items" in r.stdout and "fence: 0 items" in r.stdout
        r = quadsitl("mission", "start", *url)
        assert r.returncode == 1 and "MAV_RESULT_DENIED" in r.stdout                 # nothing to fly
    finally:
        v.stop()
