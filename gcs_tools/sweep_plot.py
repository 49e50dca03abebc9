"""``quadsitl sweep-plot DIR``: what a person looks at after a campaign, as PNG files in DIR/plots.

From ``DIR/results.parquet`` (or ``results.csv``) and ``DIR/campaign.json`` of ``quadsitl sweep``:

- ``<metric>_vs_<axis>.png``: the metric against one axis, the median of the runs at each value
  and a band from the 10th to the 90th percentile (the other axes, random draws and seeds
  pooled), one line per controller mode (the axis on ``firmware.params.ATT_MODE``, if any);
- ``heat_<metric>_<a>_x_<b>.png``: the median over two axes, one panel per controller mode
  (with a single axis besides the mode: that axis against the mode);
- ``success_<a>_x_<b>.png``: the share of runs that passed (no error, every bounded metric
  within its bound), likewise; ``success_vs_<a>.png`` with one axis.

Axes with more than ``MAX_LEVELS`` distinct values (random draws) are cut into ``BINS`` bins of
equal counts. Axes over the noise seed only are repeats, pooled like them. Runs that erred are
left out of the metric plots and count as failed in the success maps.
"""
from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import sys
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

MAX_LEVELS = 12
BINS = 8
BAND = (10.0, 90.0)          # percentiles of the spread band


class Results(NamedTuple):
    meta: dict[str, Any]
    columns: dict[str, np.ndarray]

    @property
    def rows(self) -> int:
        return len(self.columns["run_id"])


def load(directory: Path) -> Results:
    """The results of a campaign directory (Parquet if there, else the CSV journal)."""
    meta_path = directory / "campaign.json"
    if not meta_path.exists():
        raise FileNotFoundError(f"{directory}: no campaign.json (not a quadsitl sweep results directory)")
    meta = json.loads(meta_path.read_text())
    kinds = {c["name"]: c["type"] for c in meta["columns"]}
    parquet = directory / "results.parquet"
    cols: dict[str, np.ndarray] = {}
    if parquet.exists():
        import pyarrow.parquet as pq
        table = pq.read_table(parquet)
        for name in table.column_names:
            values = table.column(name).to_pylist()
            cols[name] = _array(values, kinds.get(name, "str"))
    else:
        with open(directory / "results.csv", newline="") as f:
            reader = csv.DictReader(f)
            raw = list(reader)
        for name, kind in kinds.items():
            values = [r[name] for r in raw]
            cols[name] = _array([_parse(v, kind) for v in values], kind)
    return Results(meta, cols)


def _parse(text: str, kind: str) -> Any:
    return int(text) if kind == "int" else float(text) if kind == "float" else text == "True" if kind == "bool" else text


def _array(values: list[Any], kind: str) -> np.ndarray:
    if kind == "float":
        return np.array([math.nan if v is None else v for v in values], dtype=float)
    if kind == "int":
        return np.array(values, dtype=np.int64)
    if kind == "bool":
        return np.array(values, dtype=bool)
    return np.array(values, dtype=object)


class Levels(NamedTuple):
    """An axis's levels: the index of each row's level, the levels' labels and positions."""

    level: np.ndarray                # per row: the index of its level
    labels: list[str]
    centers: np.ndarray
    name: str


def levels(name: str, values: np.ndarray, names: dict[str, str] | None = None) -> Levels:
    """The distinct values of a column (at most :data:`MAX_LEVELS`), else :data:`BINS` bins of equal counts."""
    if values.dtype == object or np.unique(values).size <= MAX_LEVELS:
        distinct = sorted(set(values.tolist()), key=lambda v: (isinstance(v, str), v))
        pos = {v: i for i, v in enumerate(distinct)}
        index = np.array([pos[v] for v in values.tolist()], dtype=np.int64)
        labels = [(names or {}).get(str(v), f"{v:g}" if isinstance(v, float) else str(v)) for v in distinct]
        numeric = all(isinstance(v, (int, float)) for v in distinct)
        centers = np.array(distinct, dtype=float) if numeric else np.arange(len(distinct), dtype=float)
        return Levels(index, labels, centers, name)
    x = values.astype(float)
    edges = np.unique(np.quantile(x, np.linspace(0.0, 1.0, BINS + 1)))
    index = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, edges.size - 2)
    centers = np.array([np.median(x[index == i]) if np.any(index == i) else math.nan for i in range(edges.size - 1)])
    labels = [f"{a:.3g}..{b:.3g}" for a, b in zip(edges[:-1], edges[1:])]
    return Levels(index, labels, centers, name)


def spread(index: np.ndarray, n: int, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per level 0..n-1: the median and the :data:`BAND` percentiles of the finite ``y`` (NaN if none)."""
    med, lo, hi = (np.full(n, math.nan) for _ in range(3))
    for i in range(n):
        v = y[(index == i) & np.isfinite(y)]
        if v.size:
            med[i] = np.median(v)
            lo[i], hi[i] = np.percentile(v, BAND)
    return med, lo, hi


def grid(ia: np.ndarray, na: int, ib: np.ndarray, nb: int, y: np.ndarray, how: str = "median") -> np.ndarray:
    """A (nb, na) map: the median of the finite ``y`` (``how="median"``) or the mean of ``y``
    (``how="mean"``, for pass rates) in each cell; NaN for an empty cell."""
    out = np.full((nb, na), math.nan)
    for a in range(na):
        for b in range(nb):
            cell = (ia == a) & (ib == b)
            v = y[cell & np.isfinite(y)] if how == "median" else y[cell]
            if v.size:
                out[b, a] = np.median(v) if how == "median" else np.mean(v)
    return out


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "_-." else "_" for ch in name)


def plot(directory: Path, out: Path | None = None) -> list[Path]:
    """Draw every plot of the campaign in ``directory``; the files written."""
    try:
        import matplotlib
    except ImportError:
        raise SystemExit("quadsitl sweep-plot needs matplotlib: pip install -e '.[plot]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = load(directory)
    out = out or directory / "plots"
    out.mkdir(parents=True, exist_ok=True)
    meta, cols = res.meta, res.columns
    if res.rows == 0:
        raise SystemExit(f"{directory}: no runs in the results yet")
    mode_names = meta.get("mode_names", {})
    mode_axis = next((a["name"] for a in meta["axes"] if a.get("mode")), None)
    numeric = [a["name"] for a in meta["axes"] if not a.get("replicate") and not a.get("mode")
               and cols[a["name"]].dtype != object and np.unique(cols[a["name"]]).size > 1]
    groups = levels(mode_axis, cols[mode_axis], mode_names) if mode_axis else None
    group_ids = range(len(groups.labels)) if groups else [0]
    ok = np.array([e == "" for e in cols["error"].tolist()], dtype=bool)
    passed = cols["passed"].astype(float)
    written: list[Path] = []
    title = f"{meta['name']}: {res.rows} runs"

    def in_group(g: int) -> np.ndarray:
        return groups.level == g if groups else np.ones(res.rows, dtype=bool)

    def save(fig: Any, name: str) -> None:
        path = out / f"{_safe(name)}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    def label(m: dict[str, Any]) -> str:
        return m["name"] + (f" [{m['unit']}]" if m["unit"] else "")

    # metric against one axis, per mode
    for m in meta["metrics"]:
        y = np.where(ok, cols[m["name"]], math.nan)
        y = np.where(np.isinf(y), math.nan, y)       # "never settled" has no place on a line
        for axis in numeric:
            lv = levels(axis, cols[axis])
            fig, ax = plt.subplots(figsize=(7, 4.2))
            for g in group_ids:
                sel = in_group(g)
                med, lo, hi = spread(lv.level[sel], len(lv.labels), y[sel])
                name = groups.labels[g] if groups else m["name"]
                line, = ax.plot(lv.centers, med, "o-", label=name)
                ax.fill_between(lv.centers, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
            ax.set_xlabel(axis)
            ax.set_ylabel(label(m))
            ax.set_title(f"{title}; median, band {BAND[0]:g}-{BAND[1]:g} %")
            ax.grid(alpha=0.3)
            ax.legend(title=mode_axis or None)
            fig.tight_layout()
            save(fig, f"{m['name']}_vs_{axis}")

    # heat maps and success maps over two axes (or one axis against the mode)
    if len(numeric) >= 2:
        pairs = [(a, b, True) for a, b in itertools.combinations(numeric, 2)]
    elif len(numeric) == 1 and groups:
        pairs = [(numeric[0], mode_axis, False)]
    else:
        pairs = []
    for a, b, per_group in pairs:
        la, lb = levels(a, cols[a]), levels(b, cols[b], mode_names if b == mode_axis else None)
        panels: list[int | None] = list(group_ids) if per_group and groups else [None]
        for m in [*meta["metrics"], None]:
            y = passed if m is None else np.where(ok, cols[m["name"]], math.nan)
            maps = []
            for panel in panels:
                sel = in_group(panel) if panel is not None else np.ones(res.rows, dtype=bool)
                maps.append(grid(la.level[sel], len(la.labels), lb.level[sel], len(lb.labels), y[sel],
                                 "mean" if m is None else "median"))
            finite = np.concatenate([mp[np.isfinite(mp)] for mp in maps]) if maps else np.array([])
            vmin, vmax = (0.0, 1.0) if m is None else (
                (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0))
            fig, axs = plt.subplots(1, len(panels), figsize=(3.9 * len(panels) + 1.0, 4.0), squeeze=False,
                                    layout="constrained")
            im = None
            for ax, panel, mp in zip(axs[0], panels, maps):
                im = ax.imshow(mp, origin="lower", aspect="auto", vmin=vmin, vmax=vmax,
                               cmap="RdYlGn" if m is None else "viridis")
                ax.set_xticks(range(len(la.labels)), la.labels, rotation=45, fontsize=8)
                ax.set_yticks(range(len(lb.labels)), lb.labels, fontsize=8)
                ax.set_xlabel(a)
                if ax is axs[0][0]:
                    ax.set_ylabel(b)
                if panel is not None and groups:
                    ax.set_title(f"{mode_axis} = {groups.labels[panel]}")
                if mp.size <= 150:
                    size = 7 if mp.shape[1] <= 6 else 5
                    for (i, j), v in np.ndenumerate(mp):
                        if np.isfinite(v):
                            ax.text(j, i, f"{v:.0%}" if m is None else f"{v:.2g}", ha="center", va="center",
                                    fontsize=size, color="white" if m is not None and v < (vmin + vmax) / 2
                                    else "black")
            what = "share of runs passed" if m is None else f"median {label(m)}"
            fig.suptitle(f"{title}: {what}", fontsize=10)
            assert im is not None
            fig.colorbar(im, ax=list(axs[0]), shrink=0.9)
            save(fig, f"success_{a}_x_{b}" if m is None else f"heat_{m['name']}_{a}_x_{b}")
    for axis in numeric if len(numeric) == 1 else []:       # the pass rate along a single axis
        lv = levels(axis, cols[axis])
        fig, ax = plt.subplots(figsize=(7, 4.2))
        for g in group_ids:
            sel = in_group(g)
            rate = grid(lv.level[sel], len(lv.labels), np.zeros(int(sel.sum()), dtype=np.int64), 1, passed[sel], "mean")[0]
            ax.plot(lv.centers, 100 * rate, "o-", label=groups.labels[g] if groups else "all")
        ax.set_xlabel(axis)
        ax.set_ylabel("runs passed [%]")
        ax.set_ylim(-5, 105)
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(title=mode_axis or None)
        fig.tight_layout()
        save(fig, f"success_vs_{axis}")
    return written


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("dir", help="a results directory of quadsitl sweep (with campaign.json, results.parquet)")
    ap.add_argument("-o", "--out", help="where the PNG files go (default DIR/plots)")


def main(a: argparse.Namespace) -> int:
    try:
        files = plot(Path(a.dir), Path(a.out) if a.out else None)
    except FileNotFoundError as exc:
        print(f"quadsitl sweep-plot: {exc}", file=sys.stderr)
        return 2
    for f in files:
        print(f)
    return 0
