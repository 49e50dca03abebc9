"""The optional compiled build (setup.py, mypyc): the same onboard logs, byte for byte."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from conftest import ROOT, ensure_stopped
from sitl_plant import scenario as scenario_mod
from test_engine import SHORTENED_S

PACKAGES = ("simlink", "fc_firmware", "sitl_plant", "gcs_tools")


@pytest.fixture(scope="module")
def compiled_tree(tmp_path_factory) -> Path:
    """A copy of the sources with the per-iteration modules compiled in place (setup.py's list)."""
    if not (shutil.which("cc") or shutil.which("gcc")):
        pytest.skip("no C compiler on this machine: the compiled build needs one")
    pytest.importorskip("mypyc")
    tree = tmp_path_factory.mktemp("compiled")
    for name in PACKAGES:
        shutil.copytree(ROOT / name, tree / name, ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    for name in ("setup.py", "pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, tree / name)
    env = {**os.environ, "QUADSITL_COMPILE": "1"}
    res = subprocess.run([sys.executable, "setup.py", "-q", "build_ext", "--inplace"], cwd=tree, env=env,
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    return tree


def test_the_compiled_build_compiles_what_setup_py_lists(compiled_tree):
    with open(ROOT / "pyproject.toml", "rb") as f:
        compiled = tomllib.load(f)["tool"]["quadsitl"]["compiled"]
    assert len(compiled) > 30
    for source in compiled:
        stem = compiled_tree / source[:-len(".py")]
        assert list(stem.parent.glob(stem.name + ".*.so")), f"{source} was not compiled"


@pytest.mark.parametrize("name", scenario_mod.shipped())
def test_compiled_logs_are_byte_identical(name, compiled_tree, flown, tmp_path):
    duration = SHORTENED_S.get(name)
    extra = ["--duration", str(duration)] if duration else []
    log = tmp_path / f"{name}.tlog"
    env = {**os.environ, "PYTHONPATH": str(compiled_tree)}
    probe = subprocess.run([sys.executable, "-c", "import fc_firmware.vehicle.autopilot as m; print(m.__file__)"],
                           cwd=compiled_tree, env=env, capture_output=True, text=True, timeout=60)
    assert probe.stdout.strip().endswith(".so"), probe.stdout + probe.stderr     # the compiled module runs
    compiled = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "run", name, "--inprocess", "--log", str(log),
                                 "--progress-s", "1000", *extra], cwd=compiled_tree, env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        reference = flown(name, *extra)       # the two-process lockstep, on the other core meanwhile
        _, err = compiled.communicate(timeout=300)
    finally:
        ensure_stopped(compiled)
    assert compiled.returncode == 0, err[-3000:]
    assert log.read_bytes() == reference.read_bytes()


def documented_compile_command() -> str:
    """The compiled build's install command, as docs/running.md gives it (the one ``sh`` block after
    "Compiled build")."""
    text = (ROOT / "docs" / "running.md").read_text()
    block = text[text.index("**Compiled build"):].split("```sh\n", 1)[1].split("```", 1)[0]
    lines = [line for line in block.splitlines() if line.strip()]
    assert len(lines) == 1 and "QUADSITL_COMPILE=1" in lines[0], lines
    return lines[0]


@pytest.mark.slow
def test_the_documented_compiled_install_works_in_a_fresh_virtual_environment(tmp_path):
    """Exactly the documented command, from a copy of the clone, in a new virtual environment with its
    own pip and nothing else (the packages come from the configured index); then the compiled modules
    are the ones imported. Minutes: the dependencies, then the C compiler (23 min on 2 cores under a load
    average of 15-20 from other jobs)."""
    if not (shutil.which("cc") or shutil.which("gcc")):
        pytest.skip("no C compiler on this machine: the compiled build needs one")
    src, venv = tmp_path / "src", tmp_path / "venv"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".git", "build", "dist", "*.egg-info", "__pycache__",
                                                             "logs", ".pytest_cache", "*.tlog", ".venv*", "*.so"))
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "QUADSITL_COMPILE")}
    env.update(VIRTUAL_ENV=str(venv), PATH=f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}")
    res = subprocess.run(["sh", "-c", documented_compile_command()], cwd=src, env=env, capture_output=True,
                         text=True, timeout=1800)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    where = subprocess.run(["python3", "-c", "import sitl_plant.model as m; print(m.__file__)"], cwd=tmp_path,
                           env=env, capture_output=True, text=True, timeout=120)
    assert where.returncode == 0, where.stderr
    compiled = Path(where.stdout.strip())
    assert compiled.suffix == ".so" and compiled.resolve().is_relative_to(venv.resolve()), compiled
