"""``quadsitl plot``: the paper's figures from the firmware's own logs (matplotlib, headless).

    quadsitl plot logs/fig4.tlog --figure 4 -o fig4.png
    quadsitl plot logs/fig5_1x.tlog logs/fig5_2x.tlog logs/fig5_4x.tlog --figure 5 -o fig5.png
    quadsitl plot logs/fig7.tlog --compare logs/fig7_fixed.tlog --figure 7 -o fig7.png
    quadsitl plot logs/fig9.tlog --compare logs/fig7_fixed.tlog --figure 9 -o fig9.png
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from gcs_tools.logread import read_log


def _plt():
    try:
        import matplotlib
    except ImportError:
        raise SystemExit("quadsitl plot needs matplotlib: pip install -e '.[plot]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def deg(x):
    return np.degrees(x)


def figure4(plt, logs, compare):
    d = read_log(logs[0])
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    a1.plot(d.t, deg(d["roll_rad"]), label=r"$\phi$")
    a1.plot(d.t, deg(d["pitch_rad"]), "--", label=r"$\theta$")
    a1.axvline(1.2, color="0.6", lw=0.8)
    a1.set_ylabel("angle [deg]")
    a1.set_title("Fig. 4: recovery from 70 deg, 0.25 N m disturbance from 1.2 s (fixed controller)")
    a1.legend()
    a2.plot(d.t, d["u2_n"], label="$u_2$")
    a2.plot(d.t, d["u3_n"], "--", label="$u_3$")
    a2.set_ylabel("input [N]")
    a2.set_xlabel("time [s]")
    a2.legend()
    return fig


def figure5(plt, logs, compare):
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for path in logs:
        d = read_log(path)
        name = str(path).rsplit("/", 1)[-1].replace(".tlog", "")
        ax.plot(d.t, deg(d["roll_rad"]), label=name)
    ax.plot(d.t, deg(d["roll_ref_rad"]), "k:", label=r"$\phi_s$")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"$\phi$ [deg]")
    ax.set_title("Fig. 5: 10 deg roll step, controller designed for Jx = 0.01 kg m^2")
    ax.legend()
    return fig


def _tilt_panels(axes, d, law: str, compare, reference_model: bool = False) -> None:
    """Roll and pitch panels: reference, the law's response, optionally its reference model and a
    comparison log (the fixed controller), one implementation for both axes."""
    other = read_log(compare) if compare else None
    for ax, axis, sym in ((axes[0], "roll", r"\phi"), (axes[1], "pitch", r"\theta")):
        ax.plot(d.t, deg(d[f"{axis}_ref_rad"]), "k:", label=f"${sym}_s$")
        if reference_model:
            ax.plot(d.t, deg(d[f"{axis}_xg_angle"]), color="0.5", label=f"${sym}_g$ (reference model)")
        ax.plot(d.t, deg(d[f"{axis}_rad"]), label=f"${sym}$ {law}")
        if other is not None:
            ax.plot(other.t, deg(other[f"{axis}_rad"]), "--", label=f"${sym}$ fixed")
        ax.set_ylabel(f"${sym}$ [deg]")
        ax.legend(loc="upper right", fontsize=8)


def figure7(plt, logs, compare):
    d = read_log(logs[0])
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    _tilt_panels(axes, d, "MIAC", compare)
    axes[0].set_title("Fig. 7: MIAC self-tuning, load change at 5 s")
    axes[2].plot(d.t, d["roll_j_hat"], label=r"$\hat J_x$")
    axes[2].plot(d.t, d["pitch_j_hat"], label=r"$\hat J_y$")
    axes[2].set_ylabel(r"$\hat J$ [kg m$^2$]")
    axes[2].legend()
    for i in range(1, 5):
        axes[3].plot(d.t, d[f"omega{i}_rad_s"] * 60 / (2 * np.pi), lw=0.8, label=f"$n_{i}$")
    axes[3].set_ylabel("rotor speed [rpm]")
    axes[3].set_xlabel("time [s]")
    axes[3].legend(ncol=4, fontsize=8)
    return fig


def figure9(plt, logs, compare):
    d = read_log(logs[0])
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    _tilt_panels(axes, d, "MRAC", compare, reference_model=True)
    axes[0].set_title("Fig. 9: MRAC self-tuning, load change at 10 s")
    axes[2].plot(d.t, deg(np.abs(d["roll_rad"] - d["roll_xg_angle"])), label=r"$|\phi - \phi_g|$")
    axes[2].plot(d.t, deg(np.abs(d["pitch_rad"] - d["pitch_xg_angle"])), label=r"$|\theta - \theta_g|$")
    axes[2].set_ylabel("model error [deg]")
    axes[2].set_xlabel("time [s]")
    axes[2].legend()
    return fig


FIGURES = {4: figure4, 5: figure5, 7: figure7, 9: figure9}


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("logs", nargs="+", help="firmware log(s); Fig. 5 takes one per inertia")
    ap.add_argument("--figure", type=int, choices=sorted(FIGURES), required=True)
    ap.add_argument("--compare", help="a second log to overlay (the fixed controller in Figs. 7 and 9)")
    ap.add_argument("-o", "--output", help="PNG file (default: fig<N>.png)")


def main(a: argparse.Namespace) -> int:
    plt = _plt()
    try:
        fig = FIGURES[a.figure](plt, a.logs, a.compare)
    except (OSError, KeyError, ValueError) as exc:
        print(f"quadsitl plot: cannot read the log: {exc}", file=sys.stderr)
        return 1
    for ax in fig.axes:
        ax.grid(True, lw=0.3)
    fig.tight_layout()
    out = a.output or f"fig{a.figure}.png"
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")
    return 0
