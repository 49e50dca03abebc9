"""``quadsitl plot``: the paper's figures from the firmware's own logs (matplotlib, headless).

    quadsitl plot logs/fig4.tlog --figure 4 -o fig4.png
    quadsitl plot logs/fig5_1x.tlog logs/fig5_2x.tlog logs/fig5_4x.tlog --figure 5 -o fig5.png
    quadsitl plot logs/fig7.tlog --compare logs/fig7_fixed.tlog --figure 7 -o fig7.png
    quadsitl plot logs/fig9.tlog --compare logs/fig7_fixed.tlog --figure 9 -o fig9.png
    quadsitl plot logs/flight.tlog --figure track -o track.png     # a flight's track and phases
    quadsitl plot logs/est_goto.tlog --figure estimation -o est.png # onboard estimate against the truth
    quadsitl plot logs/motor70.tlog --compare logs/motor70_fixed.tlog --figure motor -o motor70.png
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from fc_firmware.navigator.mission import items
from gcs_tools.logread import FlightData, LogError, read_firmware_log, warn_damage
from simlink.geo import GeoPoint, to_local


def _plt():
    try:
        import matplotlib
    except ImportError:
        raise SystemExit("quadsitl plot needs matplotlib: pip install -e '.[plot]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _read(path: str) -> FlightData:
    """A firmware log (:class:`LogError` if it is not one), its damage, if any, warned on stderr."""
    data = read_firmware_log(path)
    warn_damage("plot", str(path), data)
    return data


def deg(x):
    return np.degrees(x)


def figure4(plt, logs, compare):
    d = _read(logs[0])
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
        d = _read(path)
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
    other = _read(compare) if compare else None
    for ax, axis, sym in ((axes[0], "roll", r"\phi"), (axes[1], "pitch", r"\theta")):
        ax.plot(d.t, deg(d[f"{axis}_ref_rad"]), "k:", label=f"${sym}_s$")
        if reference_model:
            ax.plot(d.t, deg(d[f"{axis}_xg_angle"]), color="0.5", label=f"${sym}_g$ (reference model)")
        ax.plot(d.t, deg(d[f"{axis}_rad"]), label=f"${sym}$ {law}")
        if other is not None:
            ax.plot(other.t, deg(other[f"{axis}_rad"]), "--", label=f"${sym}$ fixed")
        ax.set_ylabel(f"${sym}$ [deg]")
        ax.legend(loc="upper right", fontsize=8)


def _miac_figure(plt, logs, compare, title: str):
    """Roll, pitch (with the fixed law's log to compare), MIAC's inertia estimates, rotor speeds."""
    d = _read(logs[0])
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    _tilt_panels(axes, d, "MIAC", compare)
    axes[0].set_title(title)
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


def figure7(plt, logs, compare):
    return _miac_figure(plt, logs, compare, "Fig. 7: MIAC self-tuning, load change at 5 s")


def motor(plt, logs, compare):
    """A weak motor (motor70.toml): MIAC against the fixed law (``--compare``)."""
    return _miac_figure(plt, logs, compare, "Motor 1 at 70 % thrust from 2 s: hover, square waves from 6 s")


def figure9(plt, logs, compare):
    d = _read(logs[0])
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    _tilt_panels(axes, d, "MRAC", compare, reference_model=True)
    axes[0].set_title("Fig. 9: MRAC self-tuning, load change at 10 s")
    axes[2].plot(d.t, deg(np.abs(d["roll_rad"] - d["roll_xg_angle"])), label=r"$|\phi - \phi_g|$")
    axes[2].plot(d.t, deg(np.abs(d["pitch_rad"] - d["pitch_xg_angle"])), label=r"$|\theta - \theta_g|$")
    axes[2].set_ylabel("model error [deg]")
    axes[2].set_xlabel("time [s]")
    axes[2].legend()
    return fig


PHASE_NAMES = {7: "STABILIZED", 2: "ALTCTL", 3: "POSCTL", 6: "OFFBOARD", 4 | 2 << 8: "TAKEOFF",
               4 | 3 << 8: "HOLD", 4 | 5 << 8: "RTL", 4 | 6 << 8: "LAND", 4 | 4 << 8: "MISSION"}


def _phases(d) -> list[tuple[float, float, str, bool]]:
    """(start s, end s, mode name, armed) spans of the flight."""
    spans: list[tuple[float, float, str, bool]] = []
    mode, armed = d["nav_state"], d["armed"] > 0.5
    start = 0
    for k in range(1, len(mode) + 1):
        if k == len(mode) or mode[k] != mode[start] or armed[k] != armed[start]:
            spans.append((d.t[start], d.t[k - 1], PHASE_NAMES.get(int(mode[start]), str(int(mode[start]))),
                          bool(armed[start])))
            start = k
    return spans


def track(plt, logs, compare):
    """The flown track (north over east, coloured by flight phase), height and phases over time."""
    d = _read(logs[0])
    if "north_m" not in d.columns:
        raise KeyError("the log has no navigation columns (written before flight phases existed)")
    fig = plt.figure(figsize=(11, 6))
    top = fig.add_subplot(1, 2, 1)
    right = fig.add_subplot(2, 2, 2)
    low = fig.add_subplot(2, 2, 4, sharex=right)
    spans = _phases(d)
    colours = {name: f"C{i}" for i, name in enumerate(dict.fromkeys(name for _, _, name, _ in spans))}
    for t0, t1, name, armed in spans:
        k = (d.t >= t0) & (d.t <= t1)
        top.plot(d["east_m"][k], d["north_m"][k], color=colours[name], lw=1.5 if armed else 0.6)
        low.axvspan(t0, t1, color=colours[name], alpha=0.25 if armed else 0.08, lw=0)
        if t1 - t0 > 0.05 * (d.t[-1] - d.t[0] + 1e-9):
            low.text((t0 + t1) / 2, 0.5, name if armed else f"{name}\n(disarmed)", ha="center", va="center",
                     fontsize=7, rotation=90, transform=low.get_xaxis_transform())
    home_n, home_e = d["home_north_m"][-1], d["home_east_m"][-1]
    _planned(top, d)
    top.plot([home_e], [home_n], "k^", label="home")
    top.set_xlabel("east [m]")
    top.set_ylabel("north [m]")
    top.set_aspect("equal", adjustable="datalim")
    top.set_title("track (colour: flight phase)")
    for name, c in colours.items():
        top.plot([], [], color=c, label=name)
    top.legend(fontsize=7)
    right.plot(d.t, -d["z_m"], label="height")
    right.plot(d.t, -d["down_ref_m"], "--", lw=0.8, label="reference")
    right.set_ylabel("height [m]")
    right.legend(fontsize=7)
    low.plot(d.t, np.hypot(d["vn_m_s"], d["ve_m_s"]), lw=0.8, label="ground speed [m/s]")
    low.plot(d.t, d["landed_state"], lw=0.8, label="landed state (1 ground, 2 air, 3 take-off, 4 landing)")
    low.set_xlabel("t [s]")
    low.legend(fontsize=7, loc="upper right")
    return fig


def _planned(ax, d) -> None:
    """The last stored mission (its position items, dashed, numbered), fence zones and rally points."""
    if d.origin is None or not d.plans:
        return
    origin = GeoPoint(*d.origin)

    def ne(m) -> tuple[float, float]:
        north, east, _ = to_local(origin, GeoPoint(m.x * 1e-7, m.y * 1e-7, origin.alt_m))
        return north, east
    last = {p.mission_type: p for p in d.plans}
    mission = [(seq, m) for seq, m in enumerate(last[0].items) if m.command in items.NAV_POSITION
               and not (m.x == 0 and m.y == 0)] if 0 in last else []
    if mission:
        pts = [ne(m) for _, m in mission]
        ax.plot([e for _, e in pts], [n for n, _ in pts], "k--", lw=0.8, marker="o", ms=4, mfc="none",
                label="planned (mission items)")
        for (seq, _), (n, e) in zip(mission, pts):
            ax.annotate(str(seq), (e, n), textcoords="offset points", xytext=(4, 4), fontsize=7)
    fence = last[1].items if 1 in last else []
    k = 0
    while k < len(fence):
        m = fence[k]
        style = "r-" if m.command in (items.CIRCLE_INCLUSION, items.POLYGON_INCLUSION) else "r:"
        if m.command in (items.CIRCLE_INCLUSION, items.CIRCLE_EXCLUSION):
            n, e = ne(m)
            a = np.linspace(0.0, 2.0 * np.pi, 121)
            ax.plot(e + m.param1 * np.sin(a), n + m.param1 * np.cos(a), style, lw=0.8)
            k += 1
            continue
        run = fence[k:k + max(int(m.param1), 1)]
        pts = [ne(v) for v in run] + [ne(run[0])]
        ax.plot([e for _, e in pts], [n for n, _ in pts], style, lw=0.8)
        k += len(run)
    if fence:
        ax.plot([], [], "r-", lw=0.8, label="geofence (dotted: exclusion)")
    rally = last[2].items if 2 in last else []
    if rally:
        pts = [ne(m) for m in rally]
        ax.plot([e for _, e in pts], [n for n, _ in pts], "gs", ms=5, mfc="none", label="rally points")



def _est_vs_true(ax, d, names, est: str, true: str, scale: float, unit: str, what: str) -> None:
    """One panel: each named estimate (solid) against the plant's truth (dashed, same colour)."""
    for i, name in enumerate(names):
        ax.plot(d.t, d[est.format(name)] * scale, color=f"C{i}", lw=0.9, label=f"{name}")
        ax.plot(d.t, d[true.format(name)] * scale, color=f"C{i}", lw=0.9, ls="--")
    ax.plot([], [], "k-", lw=0.9, label="estimate")
    ax.plot([], [], "k--", lw=0.9, label="truth")
    ax.set_ylabel(f"{what} [{unit}]")
    ax.legend(fontsize=7, ncol=5, loc="upper right")


def _errors(ax, d, names, est: str, true: str, scale: float, unit: str, what: str, angle: bool = False) -> None:
    """One panel: estimate - truth of each named quantity, with its RMS in the legend."""
    for i, name in enumerate(names):
        e = d[est.format(name)] - d[true.format(name)]
        if angle:
            e = (e + np.pi) % (2.0 * np.pi) - np.pi
        e = e * scale
        finite = e[np.isfinite(e)]
        r = float(np.sqrt(np.mean(finite ** 2))) if finite.size else float("nan")
        ax.plot(d.t, e, color=f"C{i}", lw=0.8, label=f"{name} (RMS {r:.3g} {unit})")
    ax.set_ylabel(f"{what} error [{unit}]")
    ax.legend(fontsize=7, ncol=3, loc="upper right")


def estimation(plt, logs, compare):
    """The onboard estimate (EST_SOURCE 1) against the plant's truth: attitude, rates, gyro bias,
    position, velocity and their errors, validity and the innovation test ratios."""
    d = _read(logs[0])
    if "roll_est_rad" not in d.columns:
        raise KeyError("the log has no estimation columns (flown on the truth: EST_SOURCE 0)")
    fig, axes = plt.subplots(4, 2, figsize=(13, 11), sharex=True)
    angles, rates, axes3 = ("roll", "pitch", "yaw"), ("p", "q", "r"), ("north", "east", "down")
    vel = ("vn", "ve", "vd")
    r2d = 180.0 / np.pi
    _est_vs_true(axes[0, 0], d, angles, "{}_est_rad", "{}_true_rad", r2d, "deg", "attitude")
    axes[0, 0].set_title("onboard estimate (solid) against the plant's truth (dashed)")
    _errors(axes[0, 1], d, angles, "{}_est_rad", "{}_true_rad", r2d, "deg", "attitude", angle=True)
    axes[0, 1].set_title("estimate - truth")
    _est_vs_true(axes[1, 0], d, rates, "{}_est_rad_s", "{}_true_rad_s", r2d, "deg/s", "body rate")
    for i, axis in enumerate("xyz"):
        axes[1, 1].plot(d.t, d[f"gyro_bias_{axis}_rad_s"], color=f"C{i}", lw=0.9, label=f"{axis}")
    axes[1, 1].set_ylabel("gyro bias estimate [rad/s]")
    axes[1, 1].legend(fontsize=7, ncol=3, loc="upper right")
    _est_vs_true(axes[2, 0], d, axes3, "{}_est_m", "{}_true_m", 1.0, "m", "position NED")
    _errors(axes[2, 1], d, axes3, "{}_est_m", "{}_true_m", 1.0, "m", "position")
    _est_vs_true(axes[3, 0], d, vel, "{}_est_m_s", "{}_true_m_s", 1.0, "m/s", "velocity NED")
    ax = axes[3, 1]
    for i, (name, label) in enumerate((("att_valid", "attitude valid"), ("xy_valid", "position valid"),
                                       ("z_valid", "height valid"))):
        ax.plot(d.t, d[name] * (1.0 - 0.05 * i), lw=1.2, label=label)
    for i, name in enumerate(("gps_pos_test_ratio", "gps_vel_test_ratio", "baro_test_ratio")):
        ax.plot(d.t, d[name], lw=0.6, color=f"C{i + 3}", label=name.replace("_", " "))
    ax.set_ylabel("validity, test ratio (> 1 rejected)")
    ax.legend(fontsize=7, ncol=2, loc="upper right")
    for a in axes[3]:
        a.set_xlabel("time [s]")
    return fig


FIGURES = {"4": figure4, "5": figure5, "7": figure7, "9": figure9, "track": track, "estimation": estimation,
           "motor": motor}


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("logs", nargs="+", help="firmware log(s); Fig. 5 takes one per inertia")
    ap.add_argument("--figure", choices=list(FIGURES), required=True,
                    help="a paper figure (4, 5, 7, 9), a flight's track and phases (track), the onboard "
                         "estimate against the truth (estimation: a log flown with EST_SOURCE 1), or a weak "
                         "motor, MIAC against the fixed law (motor: motor70.toml with --compare motor70_fixed)")
    ap.add_argument("--compare", help="a second log to overlay (the fixed controller in Figs. 7 and 9)")
    ap.add_argument("-o", "--output", help="PNG file (default: fig<N>.png)")


def main(a: argparse.Namespace) -> int:
    plt = _plt()
    try:
        fig = FIGURES[a.figure](plt, a.logs, a.compare)
    except LogError as exc:
        print(f"quadsitl plot: cannot read the log: {exc}", file=sys.stderr)
        return 2
    except KeyError as exc:           # a log without the figure's columns
        why = str(exc.args[0]) if exc.args else ""
        print(f"quadsitl plot: the log cannot draw figure {a.figure}: "
              f"{why if ' ' in why else f'it has no column {why!r}'}", file=sys.stderr)
        return 2
    for ax in fig.axes:
        ax.grid(True, lw=0.3)
    fig.tight_layout()
    out = a.output or f"fig{a.figure}.png"
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")
    return 0
