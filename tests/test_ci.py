"""`.ci/run` is the README's test command, character for character, and that command runs every test
not marked slow exactly once (its three pytest invocations split the suite by marker)."""
import re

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


def test_the_pytest_invocations_split_the_not_slow_tests_by_marker_without_overlap_or_gap():
    selections = re.findall(r'python3 -m pytest -m "([^"]+)"', readme_test_command())
    assert len(selections) >= 2
    for slow in (False, True):
        for realtime in (False, True):
            for waits in (False, True):
                marks = {"slow": slow, "realtime": realtime, "waits": waits}
                chosen = [s for s in selections if eval(s, {}, marks)]       # pytest's -m grammar is Python's here
                assert len(chosen) == (0 if slow else 1), (marks, chosen)
