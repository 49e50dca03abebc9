"""``quadsitl check`` and ``quadsitl run``'s verdict: real short flights, JUnit/JSON read back,
bad input before flying, and flights that crash, hang or leave no log reported as failures."""
import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, run_sitl
from fc_firmware.logger.flightlog import FlightLog
from fc_firmware.logger.records import ADAPT_FIELDS, CONTROL_FIELDS
from gcs_tools import check as check_mod
from gcs_tools import report
from gcs_tools import safety
from gcs_tools.logread import read_log
from sitl_plant import scenario as scenario_mod

STEP = '''[scenario]
name = "{name}"
duration_s = 2.0
[plant]
jx_kg_m2 = {jx}
[firmware.params]
VEH_ARM_START = 1
ATT_J_X = 0.01
REF_MODE = 1
REF_AXES = 1
REF_AMP_DEG = 10.0
REF_START_S = 0.5
[[expect]]
metric = "overshoot_pct"
column = "roll_rad"
unit = "deg"
reference = 10.0
step_s = 0.5
max = 5.0
[[expect]]
metric = "event"
text = "armed"
'''


def step_scenarios(folder: Path) -> None:
    """ok: the design inertia (no overshoot); over: 4 x (about 15 %, beyond the 5 % bound)."""
    folder.mkdir()
    (folder / "ok.toml").write_text(STEP.format(name="ok", jx=0.01))
    (folder / "over.toml").write_text(STEP.format(name="over", jx=0.04))


def quadsitl(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs_tools.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def overshoot_pct(log: Path) -> float:
    """Independently of the engine: the largest roll past 10 deg after 0.5 s, in % of the step."""
    d = read_log(str(log))
    return float((np.degrees(d["roll_rad"][d.t >= 0.5]).max() - 10.0) / 10.0 * 100.0)


def test_check_folder_one_passing_one_failing(tmp_path):
    step_scenarios(tmp_path / "sc")
    out, junit, js = tmp_path / "logs", tmp_path / "report.xml", tmp_path / "report.json"
    res = quadsitl("check", str(tmp_path / "sc"), "--jobs", "2", "--processes", "--out", str(out),
                   "--junit", str(junit), "--json", str(js))
    assert res.returncode == 1, res.stderr
    assert "[1/2]" in res.stderr and "[2/2]" in res.stderr
    measured = {name: overshoot_pct(out / f"{name}.tlog") for name in ("ok", "over")}
    assert measured["ok"] <= 5.0 < measured["over"]

    root = ET.parse(junit).getroot()
    assert root.tag == "testsuites"
    n_safety = len(safety.INVARIANTS)                          # the built-in invariants, after the file's 2
    assert (root.get("tests"), root.get("failures"), root.get("errors")) == (str(2 * (3 + n_safety)), "1", "0")
    suites = {s.get("name"): s for s in root.findall("testsuite")}
    assert list(suites) == ["ok", "over"]                      # input order (sorted files)
    for name, suite in suites.items():
        cases = suite.findall("testcase")
        assert [c.get("name") for c in cases][0] == "flight" and len(cases) == int(suite.get("tests")) == 3 + n_safety
        assert [c.get("name") for c in cases][3:] == [f"safety: {i.title}" for i in safety.INVARIANTS.values()]
        assert all(c.get("classname") == f"quadsitl.{name}" and float(c.get("time")) >= 0 for c in cases)
        assert float(suite.get("time")) > 0 and suite.get("errors") == "0"
    assert suites["ok"].get("failures") == "0" and not suites["ok"].findall(".//failure")
    (failure,) = suites["over"].findall(".//failure")
    assert f"measured {measured['over']:.4g} %" in failure.get("message") and "bound <= 5 %" in failure.get("message")

    data = json.loads(js.read_text())
    assert data["passed"] is False and data["summary"]["failed"] == 1 and data["summary"]["passed"] == 3 + 2 * n_safety
    by_name = {s["name"]: s for s in data["scenarios"]}
    assert by_name["ok"]["passed"] and not by_name["over"]["passed"]
    for name in ("ok", "over"):
        first = by_name[name]["expectations"][0]
        assert first["measured"] == pytest.approx(measured[name], abs=1e-9) and first["unit"] == "%"
        assert first["passed"] == (name == "ok")
        assert by_name[name]["expectations"][1]["measured"] == 1.0   # armed, once
    # the table and the summary
    assert "over" in res.stdout and "FAIL: above the maximum 5" in res.stdout
    assert (f"FAIL: 2 scenario(s) (1 failed), {4 + 2 * n_safety} expectation(s): {3 + 2 * n_safety} passed, 1 failed"
            in res.stdout)

    # the default engine (in-process): the same logs byte for byte, the same verdicts
    out2, js2 = tmp_path / "logs2", tmp_path / "report2.json"
    res = quadsitl("check", str(tmp_path / "sc" / "over.toml"), str(tmp_path / "sc" / "ok.toml"), "--jobs", "1",
                   "--out", str(out2), "--json", str(js2))
    assert res.returncode == 1, res.stderr
    for name in ("ok", "over"):
        assert (out2 / f"{name}.tlog").read_bytes() == (out / f"{name}.tlog").read_bytes()
    again = json.loads(js2.read_text())
    assert [s["name"] for s in again["scenarios"]] == ["over", "ok"]              # the order given
    for sc in again["scenarios"]:
        assert sc["expectations"] == by_name[sc["name"]]["expectations"]
        assert (sc["passed"], sc["flight"]) == (by_name[sc["name"]]["passed"], by_name[sc["name"]]["flight"])


def test_run_judges_its_flight_and_no_expect_turns_it_off(tmp_path):
    step_scenarios(tmp_path / "sc")
    res = run_sitl(tmp_path / "sc" / "over.toml", tmp_path / "a.tlog")
    assert res.returncode == 1, res.stderr
    assert "#1 overshoot_pct(roll_rad, step at 0.5 s 0 -> 10 deg)" in res.stdout and "FAIL" in res.stdout
    res = run_sitl(tmp_path / "sc" / "over.toml", tmp_path / "b.tlog", "--no-expect")
    assert res.returncode == 0 and "overshoot_pct" not in res.stdout
    assert (tmp_path / "a.tlog").read_bytes() == (tmp_path / "b.tlog").read_bytes()   # judging changes nothing
    res = run_sitl(tmp_path / "sc" / "over.toml", tmp_path / "c.tlog", "--inprocess")
    assert res.returncode == 1 and "#1 overshoot_pct" in res.stdout and "FAIL" in res.stdout, res.stderr
    res = run_sitl(tmp_path / "sc" / "ok.toml", tmp_path / "d.tlog", "--inprocess")
    n = 2 + len(safety.INVARIANTS)
    assert res.returncode == 0 and f"PASS: 1 scenario(s) (0 failed), {n} expectation(s): {n} passed" in res.stdout


def test_bad_input_exits_2_before_flying(tmp_path):
    step_scenarios(tmp_path / "sc")
    (tmp_path / "sc" / "zbad.toml").write_text(
        STEP.format(name="bad", jx=0.01) + '[[expect]]\nmetric = "max"\ncolumn = "roll_rad"\nunit = "deg"\n'
        't_s = [1.0, 9.0]\nmax = 1\n')
    out = tmp_path / "logs"
    res = quadsitl("check", str(tmp_path / "sc"), "--out", str(out))
    assert res.returncode == 2
    assert f"{tmp_path / 'sc' / 'zbad.toml'}: [expect #3] t_s = [1.0, 9.0]: window outside the flight" in res.stderr
    assert not out.exists()                                   # nothing flew
    (tmp_path / "empty").mkdir()
    for args in ([str(tmp_path / "empty")], [str(tmp_path / "missing.toml")], [str(tmp_path / "sc" / "ok.toml"), "--jobs", "0"]):
        res = quadsitl("check", *args, "--out", str(out))
        assert res.returncode == 2 and "error:" in res.stderr, args


def test_default_is_the_shipped_scenarios_with_expectations():
    names = [p.stem for p in check_mod.collect([])]
    assert names == [n for n in scenario_mod.shipped() if scenario_mod.load(scenario_mod.resolve(n)).expect]
    assert {"fig4", "fig5_1x", "fig5_2x", "fig5_4x", "fig7", "fig7_fixed", "fig9", "default", "flight"} <= set(names)
    assert "hover" not in names                      # a vehicle for ground stations: no expectations


def write_log(path: Path, samples: int) -> None:
    log = FlightLog(str(path))
    for k in range(samples):
        log.record(k * 10_000, (0.0,) * len(CONTROL_FIELDS), (0.0,) * len(ADAPT_FIELDS))
    log.close()


def test_crash_timeout_missing_and_short_logs_are_failed_cases_with_reasons(tmp_path):
    step_scenarios(tmp_path / "sc")
    (item,) = check_mod.prepare([tmp_path / "sc" / "ok.toml"], tmp_path / "logs")
    (tmp_path / "logs").mkdir()
    python = sys.executable

    def crashing(path, log, timeout_s):
        check_mod.run_child([python, "-c", "import os, signal, sys; sys.stderr.write('error: boom\\n');"
                             " os.kill(os.getpid(), signal.SIGKILL)"], timeout_s)

    def hanging(path, log, timeout_s):
        check_mod.run_child([python, "-c", "import time; time.sleep(60)"], 1.0)

    def silent(path, log, timeout_s):
        check_mod.run_child([python, "-c", "pass"], timeout_s)

    def short(path, log, timeout_s):
        write_log(log, 120)                                  # 1.2 s of a 2 s flight

    reasons = {}
    for flyer in (crashing, hanging, silent, short):
        (rep,) = check_mod.check([item], check_mod.judged(flyer), jobs=1, timeout_s=30.0, progress=lambda line: None)
        assert not rep.passed and rep.error and all(not r.passed for r in rep.results)
        reasons[flyer.__name__] = rep.error
        tree = report.junit([rep])
        root = ET.fromstring(ET.tostring(tree.getroot()))
        # the flight, its 2 expectations and the built-in invariants
        assert (root.get("failures"), root.get("errors")) == ("0", str(3 + len(safety.INVARIANTS)))
        flight = root.find("testsuite/testcase[@name='flight']/error")
        assert flight is not None and flight.get("message") == rep.error
    assert "killed by SIGKILL" in reasons["crashing"] and "error: boom" in reasons["crashing"]
    assert reasons["hanging"].startswith("timed out after 1 s")
    assert reasons["silent"].startswith("no log written at")
    assert "the log is incomplete: it ends at 1.19 s of a 2 s flight" in reasons["short"]
    write_log(item.log, 200)                                  # a stale full log must not count
    (rep,) = check_mod.check([item], check_mod.judged(silent), jobs=1, timeout_s=30.0, progress=lambda line: None)
    assert rep.error.startswith("no log written at")
    n = 2 + len(safety.INVARIANTS)
    assert report.summary([rep]).startswith(f"FAIL: 1 scenario(s) (1 failed), {n} expectation(s): 0 passed, 0 failed, "
                                            f"{n} not evaluated; 1 flight(s) failed")


def test_check_of_the_shipped_scenarios_is_the_paper_as_a_ci_gate(tmp_path):
    """No path: every shipped scenario with [[expect]] tables, in parallel; all pass, JUnit says so."""
    junit = tmp_path / "report.xml"
    res = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "check", "--jobs", "2", "--junit", str(junit),
                          "--out", str(tmp_path / "logs")], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    root = ET.parse(junit).getroot()
    suites = {s.get("name") for s in root.iter("testsuite")}
    assert {"fig4", "fig5_1x", "fig5_2x", "fig5_4x", "fig7", "fig7_fixed", "fig9", "default", "flight"} <= suites
    assert root.get("failures") == "0" and root.get("errors") == "0" and int(root.get("tests")) >= 50


LAWS_STEP = '''[scenario]
name = "{name}"
duration_s = 2.0
[plant]
jx_kg_m2 = {jx}
[firmware.params]
VEH_ARM_START = 1
ATT_J_X = 0.01
REF_MODE = 1
REF_AXES = 1
REF_AMP_DEG = 10.0
REF_START_S = 0.5
'''
OVERSHOOT = '''[[expect]]
metric = "overshoot_pct"
column = "roll_rad"
unit = "deg"
reference = 10.0
step_s = 0.5
{bounds}
'''


def test_check_laws_flies_each_scenario_with_each_law_and_judges_only_the_tables_for_it(tmp_path):
    """Two scenarios written for the fixed law x three laws. ``ok`` (design inertia): the fixed law's
    own 5 % overshoot bound (no ``laws``: its own law only), an event for every law, and a settling
    bound of 0.05 s for the cascade alone (``laws = [3]``), which no law meets. ``heavy`` (4x inertia):
    the paper's 8..25 % for its own law, INDI's < 1 % (``laws = [4]``). Only the cascade's ``ok``
    fails; the logs say which law flew, and the measured overshoots show that the tables left out
    would have failed (INDI's heavy step is below the paper's 8 %, the fixed law's above INDI's 1 %)."""
    from fc_firmware.control.tilt_axis import CASCADE, FIXED, INDI, MODE_NAMES

    sc = tmp_path / "sc"
    sc.mkdir()
    (sc / "ok.toml").write_text(LAWS_STEP.format(name="ok", jx=0.01) + OVERSHOOT.format(bounds="max = 5.0")
                                + '[[expect]]\nmetric = "event"\ntext = "armed"\nlaws = [0, 3, 4]\n'
                                + '[[expect]]\nmetric = "settling_time_s"\ncolumn = "roll_rad"\nunit = "deg"\n'
                                  'reference = 10.0\nstep_s = 0.5\nband_pct = 2.0\nmax = 0.05\nlaws = [3]\n')
    (sc / "heavy.toml").write_text(LAWS_STEP.format(name="heavy", jx=0.04) + OVERSHOOT.format(bounds="min = 8.0\nmax = 25.0")
                                   + OVERSHOOT.format(bounds="max = 1.0\nlaws = [4]"))
    out, js = tmp_path / "logs", tmp_path / "report.json"
    laws = (FIXED, CASCADE, INDI)
    res = quadsitl("check", str(sc), "--laws", "fixed,3,indi", "--jobs", "1", "--out", str(out), "--json", str(js))
    assert res.returncode == 1, res.stderr
    names = {(stem, law): f"{stem}-{MODE_NAMES[law]}" for stem in ("heavy", "ok") for law in laws}

    # the per-law copies: ATT_MODE set, only the tables for that law (the checked expectations, then the safety ones)
    for (stem, law), name in names.items():
        copy = scenario_mod.load(out / "laws" / f"{name}.toml")
        assert copy.name == name and copy.firmware["params"]["ATT_MODE"] == law
    data = json.loads(js.read_text())
    by_name = {s["name"]: s for s in data["scenarios"]}
    assert sorted(by_name) == sorted(names.values())
    n_safety = len(safety.INVARIANTS)
    tables = {("ok", FIXED): ["overshoot", "event"], ("ok", CASCADE): ["event", "settling"], ("ok", INDI): ["event"],
              ("heavy", FIXED): ["overshoot"], ("heavy", CASCADE): [], ("heavy", INDI): ["overshoot"]}
    for key, name in names.items():
        found = by_name[name]["expectations"]
        assert len(found) == len(tables[key]) + n_safety, name
        for expectation, kind in zip(found, tables[key]):
            assert kind in expectation["expectation"], (name, expectation)
        assert by_name[name]["flight"]["passed"]
        assert by_name[name]["passed"] == (key != ("ok", CASCADE)), name
        d = read_log(str(out / f"{name}.tlog"))
        assert d["roll_mode"].min() == d["roll_mode"].max() == key[1]          # the law that flew
    failed = [(s["name"], e["expectation"]) for s in data["scenarios"] for e in s["expectations"] if not e["passed"]]
    assert len(failed) == 1 and failed[0][0] == names[("ok", CASCADE)] and "settling" in failed[0][1]
    assert by_name[names[("ok", CASCADE)]]["expectations"][1]["measured"] > 0.05
    # the tables a law was not judged by would have failed it
    assert overshoot_pct(out / f"{names[('heavy', INDI)]}.tlog") < 8.0
    assert overshoot_pct(out / f"{names[('heavy', FIXED)]}.tlog") > 1.0
    assert "FAIL" in res.stdout and names[("ok", CASCADE)] in res.stdout

