"""A regular install (a wheel, not the source tree) can fly: the shipped scenarios are package data.

Builds a wheel from a copy of the repository (no build isolation, nothing downloaded), installs it
into a fresh venv that borrows the machine's numpy/scipy/pymavlink/zenoh (--system-site-packages, and
the site-packages of the environment the tests run in: inside a virtual environment the system's lack
them), and flies `quadsitl run fig4` from another directory with PYTHONPATH unset.
"""
from __future__ import annotations

import importlib.util
import os
import re
import shutil
import site
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT

IGNORE = shutil.ignore_patterns(".git", "build", "dist", "*.egg-info", "__pycache__", "logs", ".pytest_cache",
                                "*.tlog", ".venv*")


def _can_build_wheels() -> bool:
    import setuptools
    major, minor = (int(x) for x in setuptools.__version__.split(".")[:2])
    return importlib.util.find_spec("wheel") is not None or (major, minor) >= (70, 1)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The venv's bin directory, with quadsitl installed from a freshly built wheel."""
    if not _can_build_wheels():
        pytest.skip("building a wheel with this setuptools needs the 'wheel' package (it is in .[test])")
    base = tmp_path_factory.mktemp("install")
    src, dist, venv = base / "src", base / "dist", base / "venv"
    shutil.copytree(ROOT, src, ignore=IGNORE)        # the build leaves build/ and *.egg-info: not in the repo
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
                    "-q", "-w", str(dist), "."], cwd=src, env=env, check=True, timeout=120, capture_output=True)
    wheels = list(dist.glob("quadsitl-*.whl"))
    assert len(wheels) == 1, wheels
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", str(venv)],
                   check=True, timeout=120)
    borrow_site_packages(venv)
    # the venv has no pip of its own: the machine's runs in it (installs into the venv); --ignore-installed:
    # the project's editable install in the system site-packages is neither used nor touched
    subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--no-deps", "--no-index",
                    "--ignore-installed", str(wheels[0])], env=env, check=True, timeout=120, capture_output=True)
    return venv / "bin"


def borrow_site_packages(venv: Path) -> None:
    """The tests' own site-packages on the new venv's path, after its own (a path line in a .pth file:
    the .pth files there, the project's editable install among them, are not run). Run from a virtual
    environment, ``--system-site-packages`` borrows the base interpreter's, which lack the dependencies."""
    mine = [p for p in site.getsitepackages() if Path(p).is_dir()]
    if sys.prefix == sys.base_prefix or not mine:
        return
    pure = subprocess.run([str(venv / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                          capture_output=True, text=True, check=True, timeout=60).stdout.strip()
    Path(pure, "_quadsitl_test_borrowed.pth").write_text("".join(f"{p}\n" for p in mine))


def test_wheel_ships_the_scenarios(installed, tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    venv = installed.parent
    where = subprocess.run([str(installed / "python"), "-c",
                            "import sitl_plant, gcs_tools, fc_firmware, simlink\n"
                            "from sitl_plant import scenario\n"
                            "for m in (sitl_plant, gcs_tools, fc_firmware, simlink): print(m.__file__)\n"
                            "print(*scenario.shipped())"],
                           cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert where.returncode == 0, where.stderr
    *files, names = where.stdout.split("\n")[:-1]
    for f in files:                                   # the venv's copy, neither the repo nor the editable install
        assert Path(f).resolve().is_relative_to(venv.resolve()), files
    assert {"default", "fig4", "hover"} <= set(names.split())

    res = subprocess.run([str(installed / "quadsitl"), "run", "fig4", "--duration", "0.5", "--progress-s", "1000"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    log = tmp_path / "logs" / "fig4.tlog"
    assert log.exists() and log.stat().st_size > 50 * 2 * 50, res.stderr     # 50 iterations, 2 records each
    m = re.search(r"^plant: scenario 'fig4' \((.+?)\)", res.stderr, re.M)     # the file the plant flew
    assert m and Path(m.group(1)).resolve().is_relative_to(venv.resolve()), res.stderr
    assert Path(m.group(1)).parent.name == "scenarios" and Path(m.group(1)).parent.parent.name == "sitl_plant"
