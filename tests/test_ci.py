"""`.ci/run` is the README's test command, character for character, and that command runs every test
not marked slow exactly once (tests/run_suite.py's three pytest selections split the suite by marker)."""
import os
import subprocess
import sys

import conftest
import run_suite
from conftest import ROOT


def readme_test_command() -> str:
    text = (ROOT / "README.md").read_text()
    block = text[text.index("Run the tests, with lint and type check:"):].split("```sh\n", 1)[1].split("```", 1)[0]
    lines = [line for line in block.splitlines() if line.strip()]
    assert len(lines) == 1, lines
    return lines[0]


def test_ci_runs_exactly_the_readme_test_command():
    script = [line for line in (ROOT / ".ci" / "run").read_text().splitlines()
              if line.strip() and not line.startswith("#") and not line.startswith(("set ", "cd "))]
    assert script == [readme_test_command()]


def test_the_suite_runner_splits_the_not_slow_tests_by_marker_without_overlap_or_gap():
    assert readme_test_command().endswith("python3 tests/run_suite.py")
    selections = [part.marks for part in run_suite.PARTS]
    assert len(selections) == 3
    for slow in (False, True):
        for realtime in (False, True):
            for waits in (False, True):
                marks = {"slow": slow, "realtime": realtime, "waits": waits}
                chosen = [s for s in selections if eval(s, {}, marks)]       # pytest's -m grammar is Python's here
                assert len(chosen) == (0 if slow else 1), (marks, chosen)


MARKS_PLUGIN = """
def pytest_collection_modifyitems(items):
    for item in items:
        print("MARKS", item.nodeid.split("::")[0], *sorted({m.name for m in item.iter_markers()}))
"""


def test_the_parts_that_collect_only_their_marked_files_miss_no_test_so_marked(tmp_path):
    """Every test that has a part's marker (by decorator, a module's ``pytestmark`` or any other way
    pytest knows) is in one of the files that part collects."""
    (tmp_path / "marks_plugin.py").write_text(MARKS_PLUGIN)
    res = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "marks_plugin", "-s"],
                         cwd=ROOT, env={**conftest.os.environ, "PYTHONPATH": str(tmp_path)},
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    rows = [line.split()[1:] for line in res.stdout.splitlines() if line.startswith("MARKS ")]
    assert len(rows) > 1000
    for part in run_suite.PARTS:
        if part.only_marked:
            needed = {row[0] for row in rows if part.only_marked in row[1:]}
            assert needed and needed <= set(run_suite.files_marked(part.only_marked)), (part.name, needed)


def test_the_suite_runner_reports_each_part_and_fails_with_the_first_failing_one(monkeypatch, capsys):
    """The runner's own logic on stand-in pytest runs: the clients part starts first and in the background,
    the lockstep part runs niced beside it, the wall-clock part alone after both; the exit status is
    the first failing part's."""
    calls = []

    class Proc:
        def __init__(self, cmd, **kw):
            calls.append(("start", cmd[cmd.index("-m", 2) + 1]))
            self.rc = None

        def poll(self):
            return self.rc

        def wait(self):
            calls.append(("wait", "clients"))
            self.rc = 0
            return 0

    def run(cmd, **kw):
        marks = cmd[cmd.index("-m", 2) + 1]
        calls.append(("run", marks, kw.get("preexec_fn") is not None))
        return subprocess.CompletedProcess(cmd, 1 if marks == run_suite.WALL_CLOCK.marks else 0)

    monkeypatch.setattr(run_suite.subprocess, "Popen", Proc)
    monkeypatch.setattr(run_suite.subprocess, "run", run)
    assert run_suite.main(["--durations=5"]) == 1
    assert calls == [("start", run_suite.CLIENTS.marks), ("run", run_suite.LOCKSTEP.marks, True),
                     ("wait", "clients"), ("run", run_suite.WALL_CLOCK.marks, False)]
    out = capsys.readouterr().out
    assert "== lockstep: passed" in out and "== clients: passed" in out and "== wall-clock: FAILED (exit 1)" in out


def test_the_parts_write_bytecode_only_into_the_runners_own_directory(monkeypatch, tmp_path):
    """Where the environment forbids bytecode, the parts write it into the runner's directory (not the tree);
    where it does not, their environment is this one; the rest of the environment is passed on either way."""
    monkeypatch.setenv("QUADSITL_PROBE", "kept")
    monkeypatch.setenv("PYTHONDONTWRITEBYTECODE", "1")
    env = run_suite.part_env(str(tmp_path))
    assert "PYTHONDONTWRITEBYTECODE" not in env and env["PYTHONPYCACHEPREFIX"] == str(tmp_path)
    assert env["QUADSITL_PROBE"] == "kept"
    probe = [sys.executable, "-c", "import sys; print(sys.dont_write_bytecode, sys.pycache_prefix)"]
    assert subprocess.run(probe, env=env, capture_output=True, text=True).stdout.split() == ["False", str(tmp_path)]
    monkeypatch.delenv("PYTHONDONTWRITEBYTECODE")
    monkeypatch.delenv("PYTHONPYCACHEPREFIX", raising=False)
    assert run_suite.part_env(str(tmp_path)) == dict(os.environ)


def test_the_longest_modules_are_scheduled_first_and_each_exists():
    names = {p.stem for p in (ROOT / "tests").glob("test_*.py")}
    assert set(conftest.LONG_FIRST) <= names, set(conftest.LONG_FIRST) - names
