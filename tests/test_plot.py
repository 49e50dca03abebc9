"""`quadsitl plot` draws the paper's figures from the firmware's logs."""
import subprocess
import sys

import pytest

from conftest import ROOT


@pytest.mark.parametrize("figure,names,compare", [
    (4, ["fig4"], None), (5, ["fig5_1x", "fig5_2x", "fig5_4x"], None), (7, ["fig7"], "fig7_fixed"), (9, ["fig9"], None),
    ("track", ["flight"], None), ("estimation", ["est_goto"], None), ("motor", ["motor70"], "motor70_fixed"),
])
def test_plot_writes_a_png(flown, tmp_path, figure, names, compare):
    out = tmp_path / f"fig{figure}.png"
    cmd = [sys.executable, "-m", "gcs_tools.cli", "plot", *map(str, map(flown, names)), "--figure", str(figure),
           "-o", str(out)]
    if compare:
        cmd += ["--compare", str(flown(compare))]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_plot_of_a_missing_log_fails_clearly(tmp_path):
    res = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "plot", str(tmp_path / "nope.tlog"), "--figure", "4",
                          "-o", str(tmp_path / "x.png")], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert res.returncode == 2 and f"cannot read the log: {tmp_path / 'nope.tlog'}: no such file" in res.stderr
    assert "Traceback" not in res.stderr


def test_the_estimation_figure_of_a_log_flown_on_the_truth_fails_clearly(flown, tmp_path):
    res = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "plot", str(flown("fig4")), "--figure", "estimation",
                          "-o", str(tmp_path / "x.png")], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert res.returncode == 2 and "no estimation columns" in res.stderr and "EST_SOURCE 0" in res.stderr
