"""The optional compiled build (setup.py, mypyc): the same onboard logs, byte for byte."""
from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import pytest

from conftest import ROOT, ensure_stopped
from sitl_plant import scenario as scenario_mod
from test_engine import SHORTENED_S

PACKAGES = ("simlink", "fc_firmware", "sitl_plant", "gcs_tools")


#: compiled trees kept between runs, one per hash of what the build reads (sources, interpreter, mypy, compiler)
CACHE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "quadsitl" / "compiled"
KEEP_UNUSED_S = 2 * 86400.0           # entries unused this long are removed when a new one is made


def _tree_files() -> list[Path]:
    """What the compiled tree is made of: the four packages (no caches, no built modules) and setup's files."""
    files = [f for name in PACKAGES for f in (ROOT / name).rglob("*")
             if f.is_file() and "__pycache__" not in f.parts and f.suffix != ".so"]
    return sorted(files + [ROOT / name for name in ("setup.py", "pyproject.toml", "README.md")])


def build_key() -> str:
    """A hash of everything the build's result depends on: each file's path and bytes, the interpreter, mypy's
    version and the C compiler's; a change of any of them makes a new build."""
    import mypy.version

    cc = subprocess.run([shutil.which("cc") or "gcc", "--version"], capture_output=True, text=True).stdout
    h = hashlib.sha256(f"{sys.version}\n{sys.platform}\n{mypy.version.__version__}\n{cc}".encode())
    for f in _tree_files():
        h.update(str(f.relative_to(ROOT)).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:24]


def build_tree(tree: Path) -> None:
    """setup.py's compiled build of a copy of the sources, in place in ``tree``."""
    for name in PACKAGES:
        shutil.copytree(ROOT / name, tree / name, ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    for name in ("setup.py", "pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, tree / name)
    env = {**os.environ, "QUADSITL_COMPILE": "1"}
    res = subprocess.run([sys.executable, "setup.py", "-q", "build_ext", "--inplace"], cwd=tree, env=env,
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    shutil.rmtree(tree / "build", ignore_errors=True)       # the objects: only the modules are used


def _prune(keep: Path) -> None:
    """Remove the cache's entries (and left-over partial builds) unused for KEEP_UNUSED_S, except ``keep``."""
    now = time.time()
    for entry in CACHE.iterdir():
        if entry.name.startswith(keep.name) or now - entry.stat().st_mtime <= KEEP_UNUSED_S:
            continue
        if entry.is_dir():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            entry.unlink(missing_ok=True)                   # an old entry's lock


@pytest.fixture(scope="module")
def compiled_tree() -> Path:
    """A copy of the sources with the per-iteration modules compiled in place (setup.py's list), built once per
    content: kept under the user cache, keyed by build_key(), so a run whose sources did not change reuses it.
    Module-scoped: the module's tests go to one pytest-xdist worker (tests/conftest.py), which builds while the
    other runs the rest. Built under a file lock, so that other checkouts' runs make each build only once;
    a finished build is renamed into place, so a killed build leaves no entry."""
    if not (shutil.which("cc") or shutil.which("gcc")):
        pytest.skip("no C compiler on this machine: the compiled build needs one")
    pytest.importorskip("mypyc")
    CACHE.mkdir(parents=True, exist_ok=True)
    key = build_key()
    tree = CACHE / key
    with open(CACHE / f"{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not tree.is_dir():
            partial = Path(tempfile.mkdtemp(prefix=f"{key}.partial-", dir=CACHE))
            try:
                build_tree(partial)
                partial.rename(tree)
            finally:
                shutil.rmtree(partial, ignore_errors=True)
            _prune(tree)
        os.utime(tree)                                      # in use: not pruned
    return tree


def test_the_compiled_build_compiles_what_setup_py_lists(compiled_tree):
    with open(ROOT / "pyproject.toml", "rb") as f:
        compiled = tomllib.load(f)["tool"]["quadsitl"]["compiled"]
    assert len(compiled) > 30
    for source in compiled:
        stem = compiled_tree / source[:-len(".py")]
        assert list(stem.parent.glob(stem.name + ".*.so")), f"{source} was not compiled"


def compiled_env(tree: Path) -> dict[str, str]:
    """The environment the compiled tree's flights run in (from ``tree`` as their working directory)."""
    return {**os.environ, "PYTHONPATH": str(tree)}


def test_the_flights_import_the_compiled_modules(compiled_tree):
    """What every flight below imports, from the same directory and environment, is the compiled module."""
    probe = subprocess.run([sys.executable, "-c", "import fc_firmware.vehicle.autopilot as m; print(m.__file__)"],
                           cwd=compiled_tree, env=compiled_env(compiled_tree), capture_output=True, text=True,
                           timeout=60)
    assert probe.stdout.strip().endswith(".so"), probe.stdout + probe.stderr


@pytest.mark.parametrize("name", scenario_mod.shipped())
def test_compiled_logs_are_byte_identical(name, compiled_tree, flown, tmp_path):
    duration = SHORTENED_S.get(name)
    extra = ["--duration", str(duration)] if duration else []
    log = tmp_path / f"{name}.tlog"
    env = compiled_env(compiled_tree)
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
    are the ones imported. Minutes: the dependencies, then the C compiler (130 s on a quiet 2-core machine,
    23 min under a load average of 15-20 from other jobs)."""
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
