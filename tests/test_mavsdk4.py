"""MAVSDK 4 (what ``pip install mavsdk`` gives today: the native binding, ``mavsdk.asyncio``) flies
a ``quadsitl up --realtime`` vehicle: take-off, an offboard position leg, land, disarmed
(tests/mavsdk4_flight.py). The test extra keeps MAVSDK-Python 3.x (the gRPC API of its examples),
so this test makes its own virtual environment with ``mavsdk>=4`` from the package registry (the
only network it needs), kept under the user cache (``~/.cache/quadsitl/mavsdk4-venv``) and made
again only when it is missing or broken."""
import json
import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest

from conftest import ROOT, SCENARIOS
from gcs_fixtures import start_vehicle

pytestmark = [pytest.mark.slow, pytest.mark.realtime]

CACHE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "quadsitl" / "mavsdk4-venv"
REQUIREMENT = "mavsdk>=4,<5"


def mavsdk4_python() -> Path:
    """The cached environment's interpreter, with mavsdk 4 importable (made or repaired first)."""
    python = CACHE / "bin" / "python"
    check = [str(python), "-c", "import mavsdk, mavsdk.asyncio; assert mavsdk.__version__.startswith('4.')"]
    if python.exists() and subprocess.run(check, capture_output=True).returncode == 0:
        return python
    venv.EnvBuilder(clear=True, with_pip=True).create(CACHE)
    done = subprocess.run([str(python), "-m", "pip", "install", "-q", REQUIREMENT], capture_output=True, text=True,
                          timeout=600)
    if done.returncode != 0:
        pytest.skip(f"could not install {REQUIREMENT} from the package registry: {done.stderr[-800:]}")
    subprocess.run(check, check=True, timeout=60)
    return python


def test_mavsdk4_native_api_takes_off_flies_offboard_and_lands(tmp_path):
    python = mavsdk4_python()
    v = start_vehicle(SCENARIOS / "hover.toml", tmp_path, "--realtime", "--param", "COM_DISARM_LAND=0.5")
    try:
        done = subprocess.run([str(python), str(ROOT / "tests" / "mavsdk4_flight.py"), str(v.api_port)],
                              capture_output=True, text=True, timeout=260, cwd=tmp_path)
    finally:
        v.stop()
    lines = [ln for ln in done.stdout.splitlines() if ln.startswith("RESULT ")]
    assert lines, f"no result; stderr: {done.stderr[-3000:]}"
    out = json.loads(lines[-1][7:])
    assert "error" not in out, out
    assert out["mavsdk_version"].lstrip("v").startswith("4."), out
    assert out["takeoff_alt_m"] == pytest.approx(3.0, abs=0.5)
    assert out["offboard_mode"] == "OFFBOARD"
    assert out["offboard_north_m"] == pytest.approx(5.0, abs=0.5)
    assert out["disarmed"] and out["landed_alt_m"] == pytest.approx(0.0, abs=0.5)


if __name__ == "__main__":        # make the cached environment (and say where) without flying
    print(mavsdk4_python(), file=sys.stderr)
