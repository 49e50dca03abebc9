"""Scenario [mission] tables and QGroundControl .plan files to mission items: every key checked,
errors that name the file and the item, the validator's verdict before any process starts, local
items placed about the origin, a .plan written back and read again unchanged."""
import json
import math
import re
import tomllib

import pytest

from fc_firmware.navigator.mission import items as it
from fc_firmware.navigator.mission import plan as plan_mod
from fc_firmware.parameters.param_table import make_param_table
from gcs_tools import mission_cli
from gcs_tools import run as run_mod
from simlink.geo import PX4_SITL_HOME, GeoPoint, to_local

from conftest import ROOT, SCENARIOS

DATA = ROOT / "tests" / "data"


def load(tmp_path, text: str, **params):
    f = tmp_path / "s.toml"
    f.write_text(text)
    table = make_param_table()
    table.update(params)
    return plan_mod.load_file(str(f), table), f


def test_the_shipped_mission_and_the_docs_example_parse_and_place_about_the_origin(tmp_path):
    plan = plan_mod.load_file(str(SCENARIOS / "mission_square.toml"), make_param_table())
    with open(SCENARIOS / "mission_square.toml", "rb") as f:
        items = tomllib.load(f)["mission"]["items"]
    origin = GeoPoint(PX4_SITL_HOME.lat_deg + 0.001, PX4_SITL_HOME.lon_deg, PX4_SITL_HOME.alt_m + 3.0)
    placed = plan.place(origin)[it.MISSION]
    for e, item in zip(items, placed, strict=True):
        if "target_m" in e:
            n, east, d = e["target_m"]
            got = to_local(origin, GeoPoint(item.lat_deg, item.lon_deg, origin.alt_m))
            assert got[:2] == pytest.approx((n, east), abs=0.01)          # degE7: about a centimetre
            if e["command"] != "land":
                assert item.z == pytest.approx(-d) and item.frame == it.M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    doc = (ROOT / "docs" / "running.md").read_text()
    block = next(b for b in re.findall(r"```toml\n(.*?)```", doc, re.S) if "[mission]" in b)
    plan, _ = load(tmp_path, '[scenario]\nduration_s = 1.0\n' + block[block.index("\n[mission]"):block.index("[[expect]]")])
    assert [i.item.command for i in plan.mission] == [it.TAKEOFF, it.DO_CHANGE_SPEED, it.WAYPOINT, it.LOITER_TIME,
                                                      it.DO_JUMP, it.LAND]
    assert len(plan.fence) == 1 and len(plan.rally) == 1


@pytest.mark.parametrize("text,match", [
    ("[mission]\nfoo = 1\n", r"\[mission\] unknown key 'foo'; allowed: plan, items, fence, rally"),
    ("[[mission.items]]\ncommand = 'spline'\n", r"\[mission.items #1\] command = 'spline': expected one of takeoff"),
    ("[[mission.items]]\ncommand = 'waypoint'\n", r"#1\] needs a position: target_m"),
    ("[[mission.items]]\ncommand = 'waypoint'\ntarget_m = [1, 2]\n", r"target_m = \[1, 2\]: expected a list of 3"),
    ("[[mission.items]]\ncommand = 'waypoint'\ntarget_m = [1, 2, -3]\nspeed_m_s = 3\n",
     r"unknown key 'speed_m_s'; allowed: command, autocontinue, target_m"),
    ("[[mission.items]]\ncommand = 'waypoint'\nlat_deg = 47.4\nlon_deg = 8.5\n", r"needs altitude_m"),
    ("[[mission.items]]\ncommand = 'waypoint'\ntarget_m = [1, 2, -3]\nlat_deg = 47.4\n", r"not both"),
    ("[[mission.items]]\ncommand = 'takeoff'\n", r"command 'takeoff' needs altitude_m"),
    ("[[mission.items]]\ncommand = 'jump'\nto_item = -1\nrepeat = 1\n", r"to_item = -1: expected an integer >= 0"),
    ("[[mission.items]]\ncommand = 'change_speed'\nspeed_m_s = 3\nkind = 'air'\n", r"kind = 'air': expected one of"),
    ("[[mission.fence]]\ntype = 'square'\n", r"\[mission.fence #1\] type = 'square'"),
    ("[[mission.fence]]\ntype = 'polygon_inclusion'\nvertices_m = [[0, 0], [1, 1]]\n", r"at least 3 points"),
    ("[mission]\nplan = 'x.plan'\n[[mission.items]]\ncommand = 'rtl'\n", r"plan = \.\.\. excludes items"),
    ("[mission]\nplan = 'nope.plan'\n", r"nope.plan: no such plan file"),
])
def test_bad_mission_tables_are_refused_naming_file_and_key(tmp_path, text, match):
    with pytest.raises(plan_mod.PlanError, match=match) as info:
        load(tmp_path, text)
    assert str(tmp_path / "s.toml") in str(info.value) or "nope.plan" in str(info.value)


@pytest.mark.parametrize("text,match", [
    ("[[mission.items]]\ncommand = 'waypoint'\ntarget_m = [20000, 0, -5]\n",
     r"mission item 0 \(NAV_WAYPOINT\): 20000 m from home.*would get MAV_MISSION_INVALID_PARAM5_X\)"),
    ("[[mission.items]]\ncommand = 'waypoint'\ntarget_m = [20, 0, -600]\n",
     r"altitude 600 m above home outside \[0.5, 500\] m.*would get MAV_MISSION_INVALID_PARAM7\)"),
    ("[[mission.items]]\ncommand = 'jump'\nto_item = 0\nrepeat = 1\n", r"param1 jump target.*would get MAV_MISSION_INVALID_PARAM1\)"),
])
def test_a_mission_an_upload_would_refuse_is_refused_before_the_run_with_its_result(tmp_path, text, match):
    with pytest.raises(plan_mod.PlanError, match=match):
        load(tmp_path, text)
    f = tmp_path / "s.toml"
    with pytest.raises(plan_mod.PlanError):
        run_mod.validate(f)                                    # quadsitl run / up check it first too


def test_geofence_parameters_bound_the_scenario_mission(tmp_path):
    text = "[[mission.items]]\ncommand = 'waypoint'\ntarget_m = [60, 0, -5]\n"
    assert load(tmp_path, text)[0] is not None
    with pytest.raises(plan_mod.PlanError, match=r"more than 50 m"):
        load(tmp_path, text, GF_MAX_HOR_DIST=50.0)


def test_a_qgc_plan_reads_with_jumps_by_doJumpId_fence_and_rally():
    plan = plan_mod.read_plan_file(str(DATA / "loop_rally.plan"))
    raw = json.loads((DATA / "loop_rally.plan").read_text())
    items = [s.item for s in plan.mission]
    assert [i.command for i in items] == [e["command"] for e in raw["mission"]["items"]]
    jump = items[4]
    target_id = raw["mission"]["items"][4]["params"][0]
    assert jump.command == it.DO_JUMP and int(jump.param1) == next(
        k for k, e in enumerate(raw["mission"]["items"]) if e["doJumpId"] == target_id)
    assert math.isnan(items[0].param4)                          # null in the plan
    assert [s.item.command for s in plan.fence] == [it.CIRCLE_INCLUSION] + [it.POLYGON_EXCLUSION] * 4
    assert plan.rally[0].item.z == raw["rallyPoints"]["points"][0][2]


def test_a_plan_written_back_reads_the_same_items(tmp_path):
    plan = plan_mod.read_plan_file(str(DATA / "loop_rally.plan"))
    plans = {t: [s.item for s in specs] for t, specs in plan.by_type().items()}
    f = tmp_path / "back.plan"
    f.write_text(json.dumps(mission_cli.plan_json(plans)))
    again = mission_cli.read_file(str(f))

    def key(items):
        return [tuple("nan" if isinstance(v, float) and math.isnan(v) else v for v in i) for i in items]
    assert {t: key(v) for t, v in again.items()} == {t: key(v) for t, v in plans.items()}


@pytest.mark.parametrize("change,match", [
    (lambda p: p.update(fileType="Mission"), r'fileType "Plan" expected'),
    (lambda p: p["mission"]["items"].append({"type": "ComplexItem", "complexItemType": "survey"}),
     r"mission item 7: 'survey' not supported"),
    (lambda p: p["mission"]["items"][4]["params"].__setitem__(0, 42), r"DO_JUMP to doJumpId 42, which no item has"),
    (lambda p: p["mission"]["items"][2]["params"].__setitem__(4, 123.0), r"mission item 3: latitude 123.0 outside"),
    (lambda p: p["mission"]["items"][2].update(params=[0, 0, 0]), r"params must be a list of 7"),
    (lambda p: p["geoFence"]["circles"][0]["circle"].pop("radius"), r"geoFence circle 1: needs circle.center"),
])
def test_bad_plan_files_are_refused_naming_the_item(tmp_path, change, match):
    raw = json.loads((DATA / "loop_rally.plan").read_text())
    change(raw)
    f = tmp_path / "bad.plan"
    f.write_text(json.dumps(raw))
    with pytest.raises(plan_mod.PlanError, match=match):
        plan_mod.read_plan_file(str(f))


def test_a_qgc_wpl_file_reads_in_degrees_and_bad_lines_name_the_line(tmp_path):
    f = tmp_path / "m.txt"
    f.write_text("QGC WPL 110\n0 1 3 22 0 0 0 0 47.3977420 8.5455940 5 1\n1 0 2 178 1 3 -1 0 0 0 0 1\n")
    items = mission_cli.read_file(str(f))[it.MISSION]
    assert (items[0].x, items[0].y, items[0].z) == (473977420, 85455940, 5.0) and items[1].command == it.DO_CHANGE_SPEED
    f.write_text("QGC WPL 110\n0 1 3 22 0 0 0 0 47.3977420 8.5455940\n")
    with pytest.raises(mission_cli.FileError, match=r"line 2: 10 fields, a waypoint line has 12"):
        mission_cli.read_file(str(f))
