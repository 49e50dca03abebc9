"""Parameter table and scenario files: bad values give clear errors naming file, key and range."""
import subprocess
import sys

import pytest

from fc_firmware.parameters.config import ConfigError, apply_firmware_table, load_firmware_table
from fc_firmware.parameters.param_table import make_param_table
from fc_firmware.parameters.params import Param, ParamError
from sitl_plant.scenario import ScenarioError, load

from conftest import ROOT, SCENARIOS


def test_table_declares_each_param_once_with_metadata():
    t = make_param_table()
    assert len(t) >= 20
    for p in t:
        assert len(p.name) <= 16 and p.description and p.minimum <= p.default <= p.maximum
    assert t["ATT_POLE"] == 0.9 and t["HGT_GAIN"] == -70.0 and t["YAW_KP"] == 0.1


def test_out_of_range_and_wrong_type_rejected():
    t = make_param_table()
    with pytest.raises(ParamError, match=r"ATT_POLE: value 1\.5 outside allowed range \[0, 0\.999\]"):
        t.set("ATT_POLE", 1.5)
    with pytest.raises(ParamError, match="not finite"):
        t.set("ATT_POLE", float("nan"))
    with pytest.raises(ParamError, match="expected an integer"):
        t.set("REF_MODE", 1.5)
    with pytest.raises(ParamError, match="expected a number"):
        t.set("ATT_POLE", "0.9")
    with pytest.raises(ParamError, match="unknown parameter"):
        t.set("NOPE", 1)
    assert t["ATT_POLE"] == 0.9
    with pytest.raises(ParamError):
        Param("THIS_NAME_IS_TOO_LONG", 0, 0, 1, "", "x")


def test_update_is_all_or_nothing():
    t = make_param_table()
    with pytest.raises(ParamError):
        t.update({"ATT_J_X": 0.02, "ATT_POLE": 2.0})
    assert t["ATT_J_X"] == 0.01


def test_shipped_scenarios_load():
    for f in SCENARIOS.glob("*.toml"):
        sc = load(f)
        assert sc.duration_s > 0
        apply_firmware_table(make_param_table(), sc.firmware, str(f))


@pytest.mark.parametrize("text,match", [
    ("[plant]\njx = 0.01\n", r"\[plant\] unknown key 'jx'; allowed: .*jx_kg_m2"),
    ("[plant]\njx_kg_m2 = -1.0\n", r"\[plant\] jx_kg_m2 = -1\.0: outside allowed range \[1e-05, 10\]"),
    ("[plant]\nsubsteps = 2.5\n", r"substeps: expected an integer"),
    ("[initial]\nroll_deg = 'a'\n", r"roll_deg: expected a number"),
    ("[wind]\nx = 1\n", r"unknown section \[wind\]"),
    ("[[events]]\nt_s = 1.0\ntype = 'teleport'\n", r"type = 'teleport': expected one of inertia, torque, motor_fault"),
    ("[[events]]\nt_s = 1.0\ntype = 'torque'\n", r"missing key\(s\) torque_nm"),
    ("[[events]]\nt_s = 1.0\ntype = 'motor_fault'\nmotor = 5\nthrust_scale = 0.7\n", r"motor = 5: outside allowed range \[1, 4\]"),
    ("[plant\n", r"not valid TOML"),
])
def test_scenario_errors_name_file_and_key(tmp_path, text, match):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ScenarioError, match=match) as info:
        load(f)
    assert str(f) in str(info.value)


@pytest.mark.parametrize("table,match", [
    ({"params": {"ATT_POLE": 1.2}}, r"\[firmware.params\]: ATT_POLE: value 1\.2 outside allowed range \[0, 0\.999\]"),
    ({"params": {"ATT_POOL": 0.9}}, r"unknown parameter 'ATT_POOL'"),
    ({"armed": True}, r"\[firmware\] unknown key 'armed'"),
])
def test_firmware_table_errors(table, match):
    with pytest.raises(ConfigError, match=match):
        apply_firmware_table(make_param_table(), table, "x.toml")


def test_run_with_bad_scenario_exits_with_clear_message(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[firmware.params]\nATT_J_X = 5.0\n")
    res = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "run", str(f)], capture_output=True, text=True,
                         cwd=ROOT, timeout=60)
    assert res.returncode == 2
    assert "ATT_J_X: value 5 outside allowed range [0.0001, 1] kg m^2" in res.stderr
    assert str(f) in res.stderr


def test_shipped_names_resolve_to_package_data(tmp_path, monkeypatch):
    from sitl_plant import scenario
    names = scenario.shipped()
    assert {"default", "fig4", "fig5_1x", "fig7", "fig9", "hover"} <= set(names)
    assert scenario.shipped_dir() == SCENARIOS                 # inside the package, not the repository root
    monkeypatch.chdir(tmp_path)                                # any directory
    assert scenario.resolve("fig4") == SCENARIOS / "fig4.toml" == scenario.resolve("fig4.toml")
    (tmp_path / "fig4").mkdir()                                # a directory of that name is not a scenario file
    assert scenario.resolve("fig4") == SCENARIOS / "fig4.toml"
    own = tmp_path / "mine.toml"
    own.write_text("[scenario]\nduration_s = 1.0\n")
    assert scenario.resolve(str(own)) == own
    for bad in ("nope", "sub/fig4.toml"):
        with pytest.raises(ScenarioError, match=r"no such file, nor a shipped scenario \(default, .*fig4"):
            scenario.resolve(bad)


def test_plant_takes_a_shipped_name(tmp_path):
    res = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "plant", "fig4", "--port", "0",
                          "--accept-timeout-s", "0.1"], capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert res.returncode == 3, res.stderr                    # loaded, listened, nobody connected
    assert "scenario 'fig4'" in res.stderr and str(SCENARIOS / "fig4.toml") in res.stderr


def test_integer_parameters_stay_int_from_every_source(tmp_path):
    """Defaults, a set with a float of integral value, the scenario's [firmware.params] and the
    plant's sample period: integer parameters are ``int``, floats ``float``."""
    t = make_param_table()
    assert all(type(t[p.name]) is (int if p.integer else float) for p in t)
    t.set("VEH_PERIOD_US", 5000.0)
    t.set("ATT_J_X", 1)
    assert type(t["VEH_PERIOD_US"]) is int and type(t["ATT_J_X"]) is float
    apply_firmware_table(t, {"params": {"REF_MODE": 2.0, "VEH_PERIOD_US": 4000}}, "x.toml")
    assert type(t["REF_MODE"]) is int and t["VEH_PERIOD_US"] == 4000
    f = tmp_path / "s.toml"
    f.write_text("[plant]\nsample_period_us = 2500\n[firmware.params]\nSUP_ENABLE = 1.0\n")
    t2 = make_param_table()
    load_firmware_table(t2, str(f))
    assert type(t2["VEH_PERIOD_US"]) is int and t2["VEH_PERIOD_US"] == 2500 and type(t2["SUP_ENABLE"]) is int
