"""Stability margins of the firmware's loops (tilt, height, vertical and horizontal position).

    quadsitl margins                          # the shipped airframes and loop rates (docs/control.md)
    quadsitl margins x250_step --att-pole 0.92
    quadsitl margins --poles                  # also the tilt poles: the paper's, or the fastest with 2 samples

The tilt loop is computed for each tilt law with the firmware's gains for it: the fixed law's
integral state controller (the paper's design; MIAC's with its estimate at the design inertia),
PX4's cascade (ATT_MODE 3) and INDI (ATT_MODE 4); a second table says for each whether
it tolerates 2 samples and 20 ms of extra transport delay.

Each loop is the firmware's discrete design as the firmware builds it (its parameter table from the
scenario file: airframe, loop period, VEH_DESIGN_T_US mapping; the gains from the firmware's own
controller objects), around the linearised plant at hover with the airframe's first-order motor
lag, discretised exactly (zero-order hold over the loop period, as the plant holds each command).
The loop is broken at the plant input: the tilt loops at u2/u3 (torque / L), the height loops at
u1, the horizontal position loop at u2/u3 with the tilt loop and the position cascade closed.
Margins come from the frequency response on the unit circle (scipy.signal.dlti): gain margins
(the gain increase, and for loops with three integrators the gain decrease, that puts a closed
loop pole on the unit circle), phase margin, and the delay margin PM / omega_c, the extra
transport delay the loop tolerates, in seconds and in samples; the largest whole number of samples
is checked on the closed loop's eigenvalues with the delay as z^-N states.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Mapping, NamedTuple, Sequence

import numpy as np
from scipy import linalg, optimize, signal

if TYPE_CHECKING:
    from fc_firmware.control.cascade import CascadeGains
    from fc_firmware.control.indi import IndiConfig

#: the shipped scenarios whose airframe and loop rate the table covers (one per airframe and rate)
SHIPPED = ("fig5_1x", "x250_step", "x250_step_250hz", "rotorpy_x_fig7")
#: docs/control.md's generated tables (``quadsitl margins --docs`` rewrites them; tests/test_margins.py checks them)
DOC = Path(__file__).resolve().parents[1] / "docs" / "control.md"
BEGIN, END = "<!-- BEGIN MARGINS (generated: quadsitl margins --docs) -->", "<!-- END MARGINS -->"
BEGIN_LAWS, END_LAWS = ("<!-- BEGIN TILT LAWS DELAY (generated: quadsitl margins --docs) -->",
                        "<!-- END TILT LAWS DELAY -->")
BEGIN_POLES, END_POLES = ("<!-- BEGIN TILT POLES (generated: quadsitl margins --docs) -->",
                          "<!-- END TILT POLES -->")
#: the extra transport delay the designs should tolerate [samples]
DELAY_REQUIRED = 2
#: ... and the same time at every loop rate [s] (2 samples at 100 Hz)
DELAY_REQUIRED_S = 0.02
#: ... with damping left: with that delay the slowest closed-loop mode decays at least this fast
#: (time constant [s]; merely stable is not enough: at the stability boundary the loop rings undamped)
DECAY_MAX_S = 2.0
#: the loops and where each is broken
TILT = "roll/pitch tilt, at u2/u3"
HEIGHT = "height (HGT), at u1"
VERTICAL = "vertical position (MPC_Z), at u1"
HORIZONTAL = "horizontal position (MPC_XY), at u2/u3"
HORIZONTAL_REF = "horizontal position (MPC_XY), at the tilt reference"
CASCADE_TILT = "roll/pitch tilt, PX4 cascade (ATT_MODE 3), at u2/u3"
INDI_TILT = "roll/pitch tilt, INDI (ATT_MODE 4), at u2/u3"
#: the tilt loops, one per law (the per-axis loops: pitch's too where the axes differ)
TILT_LOOPS = (TILT, CASCADE_TILT, INDI_TILT)


class Plant(NamedTuple):
    """The plant's physics the loops see (linearised at hover)."""

    inertia_kg_m2: float        # the tilt axis's inertia (roll: J_x, pitch: J_y)
    lever_m: float              # L: the torque is L u2
    mass_kg: float
    gravity_m_s2: float
    motor_tau_s: float          # first-order lag of the rotors (0: none)


class Loop(NamedTuple):
    """A loop broken at the plant input: x(k+1) = A x + B u_in, u_out = C x (the controller's command).

    Closed as u_in = u_out; the loop gain (negative-feedback convention) is L(z) = -C (zI - A)^-1 B.
    ``R`` is how the reference enters the closed loop's state, ``Y`` the row picking the controlled output."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    R: np.ndarray
    Y: np.ndarray
    period_s: float

    def dlti(self) -> signal.dlti:
        """L(z) as zeros, poles and gain: the zeros the finite generalised eigenvalues of the Rosenbrock
        pencil, the poles the eigenvalues of A (scipy's state space to transfer function route
        loses the zeros near z = 1 of these loops to cancellation)."""
        n = self.A.shape[0]
        pencil = np.block([[self.A, self.B], [-self.C, np.zeros((1, 1))]])
        mass = np.zeros((n + 1, n + 1))
        mass[:n, :n] = np.eye(n)
        zeros = linalg.eigvals(pencil, mass)
        zeros = zeros[np.isfinite(zeros)]
        poles = np.linalg.eigvals(self.A)
        z0 = np.exp(0.3j)
        k = self.gain(0.3 / self.period_s) / (np.prod(z0 - zeros) / np.prod(z0 - poles))
        return signal.dlti(zeros, poles, float(k.real), dt=self.period_s)

    def gain(self, omega_rad_s: float) -> complex:
        """L(e^{j omega T})."""
        z = np.exp(1j * omega_rad_s * self.period_s)
        n = self.A.shape[0]
        return complex(-(self.C @ np.linalg.solve(z * np.eye(n) - self.A, self.B))[0, 0])

    def closed(self, gain: float = 1.0, delay: int = 0) -> np.ndarray:
        """The closed loop's state matrix with u_in = gain * z^-delay u_out (delay as shift registers)."""
        n = self.A.shape[0]
        if delay == 0:
            return self.A + gain * self.B @ self.C
        m = n + delay
        a = np.zeros((m, m))
        a[:n, :n] = self.A
        a[:n, m - 1:m] = gain * self.B          # the plant takes the oldest register
        a[n, :n] = self.C[0]                     # the newest register takes this command
        for i in range(1, delay):
            a[n + i, n + i - 1] = 1.0
        return a


class Margins(NamedTuple):
    crossover_rad_s: float          # the gain crossover that sets the delay margin
    gain_up_db: float               # gain increase to instability (inf: none)
    gain_down_db: float             # gain decrease to instability, negative dB (-inf: none)
    phase_deg: float
    delay_s: float                  # PM / omega_c (the least over the gain crossovers)
    delay_samples: float            # delay_s / T
    delay_samples_max: int          # the largest whole number of samples the closed loop survives (eigenvalues)


def spectral_radius(a: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(a))))


def stable(a: np.ndarray) -> bool:
    return spectral_radius(a) < 1.0


# -- the plant, discretised ---------------------------------------------------------------------
def _lagged(a: np.ndarray, b: np.ndarray, gain_rows: Sequence[tuple[int, float]],
            tau_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of a continuous plant whose input enters rows ``gain_rows`` (row, factor), behind a
    first-order lag tau_s (an extra, last state: the delivered input) unless tau_s is 0."""
    n = a.shape[0]
    if tau_s <= 0.0:
        for row, k in gain_rows:
            b[row, 0] = k
        return a, b
    a2 = np.zeros((n + 1, n + 1))
    a2[:n, :n] = a
    for row, k in gain_rows:
        a2[row, n] = k
    a2[n, n] = -1.0 / tau_s
    b2 = np.zeros((n + 1, 1))
    b2[n, 0] = 1.0 / tau_s
    return a2, b2


def _zoh(a: np.ndarray, b: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    ad, bd, *_ = signal.cont2discrete((a, b, np.eye(a.shape[0]), np.zeros((a.shape[0], 1))), period_s,
                                      method="zoh")
    return ad, bd


def tilt_plant(pl: Plant, period_s: float, horizontal: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """States (angle, rate[, position, velocity][, delivered u]); J angle'' = L u, and with
    ``horizontal`` the horizontal motion the tilt drives at hover, p'' = g angle (roll, east)."""
    n = 4 if horizontal else 2
    a = np.zeros((n, n))
    a[0, 1] = 1.0
    if horizontal:
        a[2, 3] = 1.0
        a[3, 0] = pl.gravity_m_s2
    ac, bc = _lagged(a, np.zeros((n, 1)), [(1, pl.lever_m / pl.inertia_kg_m2)], pl.motor_tau_s)
    return _zoh(ac, bc, period_s)


def vertical_plant(pl: Plant, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """States (z, w[, delivered thrust]), NED z down: m w' = m g - u1, linearised at hover."""
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    ac, bc = _lagged(a, np.zeros((2, 1)), [(1, -1.0 / pl.mass_kg)], pl.motor_tau_s)
    return _zoh(ac, bc, period_s)


# -- the controllers as discrete state space: xc(k+1) = Ac xc + Bc y, u = Cc xc + Dc y -----------
class Controller(NamedTuple):
    Ac: np.ndarray
    Bc: np.ndarray
    Cc: np.ndarray
    Dc: np.ndarray
    Rc: np.ndarray          # how the reference enters xc
    Dr: float = 0.0         # and u directly


def tilt_controller(k_angle: float, k_rate: float, k_i: float) -> Controller:
    """The integral state controller (attitude.py) on y = (angle, rate):
    x_I(k+1) = x_I + r - angle,  u = -k_angle angle - k_rate rate + k_i x_I."""
    return Controller(np.array([[1.0]]), np.array([[-1.0, 0.0]]), np.array([[k_i]]),
                      np.array([[-k_angle, -k_rate]]), np.array([[1.0]]))


def velocity_cascade(kp: float, kv: float, ki: float, kd: float, period_s: float, scale: float) -> Controller:
    """PX4's position P and velocity PID with the derivative on the measurement (position.py), on
    y = (position, velocity), xc = (velocity integral, last velocity), the reference a position:

        e = kp (r - p) - v,   a = kv e + I - kd (v - v_prev) / dt,   I(k+1) = I + ki e dt,

    output ``scale`` * a (vertical: u1 - m g = -m a_z; horizontal: the tilt reference a / g)."""
    dt = period_s
    e_y, e_r = np.array([-kp, -1.0]), kp
    a_x, a_y, a_r = np.array([1.0, kd / dt]), kv * e_y + np.array([0.0, -kd / dt]), kv * e_r
    return Controller(np.array([[1.0, 0.0], [0.0, 0.0]]), np.array([ki * dt * e_y, [0.0, 1.0]]),
                      scale * a_x[None, :], scale * a_y[None, :], np.array([[ki * dt * e_r], [0.0]]), scale * a_r)


def cascade(inner: Controller, outer: Controller) -> Controller:
    """``outer`` (on its measurements y_o) giving ``inner``'s reference: one controller on (y_i, y_o)."""
    ni, no = inner.Ac.shape[0], outer.Ac.shape[0]
    mi, mo = inner.Bc.shape[1], outer.Bc.shape[1]
    Ac = np.block([[inner.Ac, inner.Rc @ outer.Cc], [np.zeros((no, ni)), outer.Ac]])
    Bc = np.block([[inner.Bc, inner.Rc @ outer.Dc], [np.zeros((no, mi)), outer.Bc]])
    Rc = np.vstack([inner.Rc * outer.Dr, outer.Rc])
    Cc = np.hstack([inner.Cc, inner.Dr * outer.Cc])
    Dc = np.hstack([inner.Dc, inner.Dr * outer.Dc])
    assert Bc.shape[1] == mi + mo
    return Controller(Ac, Bc, Cc, Dc, Rc, inner.Dr * outer.Dr)


def _linear_rows(n_states: int, n_meas: int) -> Callable[[int], np.ndarray]:
    """Unit rows over (controller states, measurements, reference): the variables a law's equations
    combine, for :func:`_controller` to split."""
    eye = np.eye(n_states + n_meas + 1)
    return lambda i: eye[i]


def _controller(next_rows: Sequence[np.ndarray], u_row: np.ndarray, n_states: int) -> Controller:
    """The controller whose next states and output are these rows over (states, measurements, reference)."""
    nxt = np.array(next_rows)
    m = u_row.size - n_states - 1
    return Controller(nxt[:, :n_states], nxt[:, n_states:n_states + m], u_row[None, :n_states],
                      u_row[None, n_states:n_states + m], nxt[:, -1:], float(u_row[-1]))


def px4_cascade_controller(g: "CascadeGains", period_s: float) -> Controller:
    """PX4's cascade (cascade.py) on y = (angle, rate), xc = (last rate, rate integrator), small signals
    (the rate-setpoint limit and the integrator's attenuation and limits inactive):

        rate_sp = Kp (r - angle),  e = rate_sp - rate,
        u = P e + x_I - D (rate - last rate) / T + FF rate_sp,   x_I(k+1) = x_I + I e T."""
    v = _linear_rows(2, 2)
    last, x_i, angle, rate, r = (v(i) for i in range(5))
    rate_sp = g.angle_p * (r - angle)
    e = rate_sp - rate
    u = g.rate_p * e + x_i - g.rate_d * (rate - last) / period_s + g.rate_ff * rate_sp
    return _controller([rate, x_i + g.rate_i * period_s * e], u, 2)


def indi_controller(cfg: "IndiConfig") -> Controller:
    """INDI (indi.py) on y = (angle, rate), its own last output the achieved input (no saturation),
    xc = (actuator model, last u, actuator filter (2), rate filter (2), last filtered rate):

        mean = the actuator model's mean over the interval with the last u held (first-order, INDI_ACT_TAU_S),
        u_f = LP(mean),  rate_f = LP(rate),  nu = K_att (r - angle) - K_rate rate,
        u = u_f + (nu - (rate_f - last rate_f) / T) / G,

    LP the firmware's second-order low-pass in direct form II transposed (its coefficients)."""
    from fc_firmware.control.filters import SecondOrderLowPass

    T, tau = cfg.period_s, cfg.act_tau_s
    decay = math.exp(-T / tau) if tau > 0.0 else 0.0
    share = tau / T * (1.0 - decay) if tau > 0.0 else 0.0       # of the start value in the interval's mean
    lp = SecondOrderLowPass(cfg.filter_hz, T)
    (b0, b1, b2), (a1, a2) = lp.b, lp.a
    v = _linear_rows(7, 2)
    act, last_u, fa1, fa2, fr1, fr2, last_rf, angle, rate, r = (v(i) for i in range(10))
    mean = (1.0 - share) * last_u + share * act
    u_f = b0 * mean + fa1
    rate_f = b0 * rate + fr1
    nu = cfg.att_k * (r - angle) - cfg.rate_k * rate
    u = u_f + (nu - (rate_f - last_rf) / T) / cfg.effectiveness
    return _controller([(1.0 - decay) * last_u + decay * act, u,
                        b1 * mean - a1 * u_f + fa2, b2 * mean - a2 * u_f,
                        b1 * rate - a1 * rate_f + fr2, b2 * rate - a2 * rate_f, rate_f], u, 7)


def pdt1_controller(b0: float, b1: float, pole: float) -> Controller:
    """The paper's height loop (height.py, filters.py) on y = (z,): u1 - m g = G(z) (r - z),
    G = (b0 z + b1) / (z - pole) = b0 + (b1 + b0 pole) / (z - pole)."""
    return Controller(np.array([[pole]]), np.array([[-1.0]]), np.array([[b1 + b0 * pole]]),
                      np.array([[-b0]]), np.array([[1.0]]), b0)


def close(ad: np.ndarray, bd: np.ndarray, measured: Sequence[int], c: Controller, output: int,
          period_s: float) -> Loop:
    """The loop of plant (ad, bd) measured in states ``measured`` and controller ``c``, broken at u."""
    n, m = ad.shape[0], c.Ac.shape[0]
    cp = np.zeros((len(measured), n))
    for i, s in enumerate(measured):
        cp[i, s] = 1.0
    A = np.block([[ad, np.zeros((n, m))], [c.Bc @ cp, c.Ac]])
    B = np.vstack([bd, np.zeros((m, 1))])
    C = np.hstack([c.Dc @ cp, c.Cc])
    R = np.vstack([bd * c.Dr, c.Rc])          # the closed loop's reference input
    Y = np.zeros((1, n + m))
    Y[0, output] = 1.0
    return Loop(A, B, C, R, Y, period_s)


# -- the firmware's loops -------------------------------------------------------------------------
def firmware_loops(params: Mapping[str, float], plant: Plant, gains: tuple[float, float, float] | None = None,
                   axis: str = "roll") -> dict[str, Loop]:
    """The loops of the firmware built from ``params`` (its table), around ``plant``, for the tilt
    ``axis`` (roll: horizontal east; pitch: north, the same loop with pitch's gains). ``gains``
    (k_angle, k_rate, k_i): other tilt gains than the firmware's (another pole)."""
    from fc_firmware.vehicle.inner_loop import GRAVITY_M_S2, InnerLoop
    from fc_firmware.parameters.param_table import make_param_table

    table = make_param_table()
    table.update(dict(params))
    fc = InnerLoop(table)            # the firmware's own controllers, gains and filters
    T = fc.roll.cfg.period_s
    p = params
    tilt = tilt_controller(*(tuple(fc.axes[axis].isc.gains) if gains is None else gains))
    height = fc.height.controller
    vertical = vertical_plant(plant, T)
    outer = velocity_cascade(p["MPC_XY_P"], p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_D_ACC"], T,
                             1.0 / GRAVITY_M_S2)
    horizontal = tilt_plant(plant, T, horizontal=True)
    inner = close(*horizontal, (0, 1), tilt, 0, T)          # the tilt loop closed: input its reference
    loops = {
        TILT: close(*tilt_plant(plant, T), (0, 1), tilt, 0, T),
        HEIGHT: close(*vertical, (0,), pdt1_controller(height.b0, height.b1, height.pole), 0, T),
        VERTICAL: close(*vertical, (0, 1), velocity_cascade(p["MPC_Z_P"], p["MPC_Z_VEL_P_ACC"], p["MPC_Z_VEL_I_ACC"],
                                                            p["MPC_Z_VEL_D_ACC"], T, -p["VEH_MASS"]), 0, T),
        HORIZONTAL: close(*horizontal, (0, 1, 2, 3), cascade(tilt, outer), 2, T),
        HORIZONTAL_REF: close(inner.closed(), inner.R, (2, 3), outer, 2, T),
    }
    if gains is None:        # the other tilt laws' loops, with the firmware's gains for them
        cfg = fc.axes[axis].cfg
        loops[CASCADE_TILT] = close(*tilt_plant(plant, T), (0, 1), px4_cascade_controller(cfg.cascade, T), 0, T)
        loops[INDI_TILT] = close(*tilt_plant(plant, T), (0, 1), indi_controller(cfg.indi), 0, T)
    return loops


def tilt_gains_for_pole(params: Mapping[str, float], pole: float) -> tuple[float, float, float]:
    """The firmware's fixed gains with the triple pole ``pole`` at the loop period (tilt_gains)."""
    from fc_firmware.control.attitude import tilt_gains

    T = params["VEH_PERIOD_US"] * 1e-6
    return tuple(tilt_gains(T, params["VEH_ARM_L"], params["ATT_J_X"], (pole,) * 3))    # type: ignore[return-value]


# -- margins --------------------------------------------------------------------------------------
def _roots(f: Callable[[float], float], w: np.ndarray, v: np.ndarray) -> list[float]:
    """The zeros of f on the grid w (values v), refined by Brent's method."""
    out = []
    for i in np.flatnonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0):
        out.append(float(optimize.brentq(f, w[i], w[i + 1], xtol=1e-12)))
    return out


def margins(loop: Loop, points: int = 20000) -> Margins:
    """Gain, phase and delay margins of ``loop`` from its frequency response (scipy's dfreqresp)."""
    T = loop.period_s
    nyquist = math.pi / T
    w = np.concatenate([np.geomspace(1e-3, nyquist * 0.999, points), [nyquist * (1.0 - 1e-9)]])
    _, h = signal.dfreqresp(loop.dlti(), w * T)
    h = np.asarray(h).ravel()
    cross = _roots(lambda x: abs(loop.gain(x)) - 1.0, w, np.abs(h) - 1.0)
    phase_cross = [x for x in _roots(lambda x: loop.gain(x).imag, w, h.imag) if loop.gain(x).real < 0.0]
    critical = [-1.0 / loop.gain(x).real for x in phase_cross]
    if loop.gain(nyquist).real < 0.0:             # L is real at the Nyquist frequency
        critical.append(-1.0 / loop.gain(nyquist).real)
    up = min((k for k in critical if k > 1.0), default=math.inf)
    down = max((k for k in critical if k < 1.0), default=0.0)
    best = (math.inf, math.nan, math.nan)        # (delay, omega_c, phase margin)
    for x in cross:
        pm = math.pi + math.atan2(loop.gain(x).imag, loop.gain(x).real)   # in [0, 2 pi)
        pm = pm if pm < 2 * math.pi else 0.0
        best = min(best, (pm / x, x, pm))
    delay, omega_c, pm = best
    n_max = delay_samples_max(loop, math.ceil(delay / T) + 2)
    pm_deg = math.degrees(pm) if pm <= math.pi else math.degrees(pm) - 360.0
    return Margins(omega_c, 20 * math.log10(up), 20 * math.log10(down) if down > 0 else -math.inf, pm_deg,
                   delay, delay / T, n_max)


def delay_samples_max(loop: Loop, limit: int = 100) -> int:
    """The largest N (up to ``limit``) such that the loop with 0..N samples of extra delay is stable
    (the eigenvalues of the closed loop with the delay as states); -1: unstable without delay."""
    n = -1
    while n < limit and stable(loop.closed(delay=n + 1)):
        n += 1
    return n


def response(loop: Loop, reference: np.ndarray | Sequence[float]) -> np.ndarray:
    """The closed loop's output for the reference sequence ``reference`` (one value a sample), from
    rest (the output at each sample, before that sample's command, as the firmware logs it)."""
    a = loop.closed()
    x = np.zeros((a.shape[0], 1))
    y = np.empty(len(reference))
    for k, r in enumerate(reference):
        y[k] = (loop.Y @ x)[0, 0]
        x = a @ x + loop.R * r
    return y


def step_response(loop: Loop, amplitude: float, start_s: float, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(time_us, output) of the closed loop for a reference step of ``amplitude`` at ``start_s``."""
    t_us = np.arange(round(duration_s / loop.period_s)) * round(loop.period_s * 1e6)
    return t_us, response(loop, np.where(t_us >= round(start_s * 1e6), amplitude, 0.0))


# -- the shipped cases ----------------------------------------------------------------------------
class Case(NamedTuple):
    scenario: str
    airframe: str
    rate_hz: float
    params: dict[str, float]
    plant: Plant                # roll's inertia
    plant_pitch: Plant          # pitch's


def load_case(name: str | Path) -> Case:
    """The firmware's parameter table and the plant of scenario ``name`` (a shipped name or a file)."""
    import tomllib

    from fc_firmware.parameters.config import load_firmware_table
    from fc_firmware.parameters.param_table import make_param_table
    from simlink import airframe
    from sitl_plant import scenario

    path = scenario.resolve(name)
    sc = scenario.load(path)
    table = make_param_table()
    load_firmware_table(table, str(path))
    with open(path, "rb") as f:
        frame = tomllib.load(f).get("plant", {}).get("airframe", airframe.DEFAULT)
    p = dict(table.values)
    pl = sc.plant
    plant = Plant(pl.jx_kg_m2, pl.arm_length_m, pl.mass_kg, pl.gravity_m_s2, pl.motor_tau_s)
    return Case(sc.name, frame, 1e6 / sc.sample_period_us, p, plant, plant._replace(inertia_kg_m2=pl.jy_kg_m2))


def case_loops(case: Case, gains: tuple[float, float, float] | None = None) -> list[tuple[str, Loop]]:
    """(name, loop) of every loop; the tilt loops once for roll and pitch when they are the same
    (design and plant inertia), else the pitch axis's too (its horizontal loop flies north)."""
    loops = list(firmware_loops(case.params, case.plant, gains).items())
    if case.params["ATT_J_X"] == case.params["ATT_J_Y"] and case.plant == case.plant_pitch:
        return loops
    loops = [(name.replace("roll/pitch", "roll"), loop) for name, loop in loops]
    pitch = firmware_loops(case.params, case.plant_pitch, gains, axis="pitch")
    return loops + [(name.replace("roll/pitch", "pitch"), pitch[name])
                    for name in (*TILT_LOOPS, HORIZONTAL, HORIZONTAL_REF) if name in pitch]


def case_rows(case: Case, gains: tuple[float, float, float] | None = None) -> list[tuple[str, Margins]]:
    """(loop, margins) of every loop of :func:`case_loops`."""
    return [(name, margins(loop)) for name, loop in case_loops(case, gains)]


def is_tilt_law_loop(name: str) -> bool:
    """Whether ``name`` (of :func:`case_loops`) is a tilt law's loop at the torque input (any axis)."""
    return any(name == t.replace("roll/pitch", axis) for t in TILT_LOOPS for axis in ("roll/pitch", "roll", "pitch"))


def _tilt(case: Case, pole: float) -> Loop:
    return firmware_loops(case.params, case.plant, tilt_gains_for_pole(case.params, pole))[TILT]


def tilt_delay_samples_max(case: Case, pole: float) -> int:
    """Whole samples of extra delay the tilt loop with triple pole ``pole`` survives (eigenvalues)."""
    return delay_samples_max(_tilt(case, pole))


def time_constant_s(loop: Loop, delay: int) -> float:
    """The slowest closed-loop mode's time constant with ``delay`` samples of extra delay (inf: not stable)."""
    r = spectral_radius(loop.closed(delay=delay))
    return -loop.period_s / math.log(r) if r < 1.0 else math.inf


def tolerates(loop: Loop, required: int = DELAY_REQUIRED) -> bool:
    """``loop`` stable with 0 .. ``required`` samples of extra delay, its slowest mode's time constant
    at most DECAY_MAX_S with each."""
    return all(time_constant_s(loop, n) <= DECAY_MAX_S for n in range(required + 1))


def tilt_tolerates(case: Case, pole: float, required: int = DELAY_REQUIRED) -> bool:
    """The tilt loop with triple pole ``pole`` tolerates ``required`` samples of extra delay (:func:`tolerates`)."""
    return tolerates(_tilt(case, pole), required)


def _at_loop_period(params: Mapping[str, float], pole: float) -> float:
    """``pole`` as the firmware states ATT_POLE (for VEH_DESIGN_T_US), mapped to the loop period."""
    from fc_firmware.control.discrete import period_ratio, pole_at

    return pole_at(pole, period_ratio(params))


def paper_pole(case: Case) -> float:
    """The paper's tilt pole (ATT_POLE's declared default, 0.9 for 10 ms) at the case's loop period."""
    from fc_firmware.parameters.param_table import make_param_table

    return _at_loop_period(case.params, float(make_param_table()["ATT_POLE"]))


def chosen_pole(case: Case, required: int = DELAY_REQUIRED, digits: int = 3) -> float:
    """The tilt pole at the loop period the airframe should fly: the paper's (mapped to the loop
    period) if its tilt loop tolerates ``required`` samples of extra delay (:func:`tilt_tolerates`),
    else the fastest triple pole (rounded up to ``digits``) between it and 0.999 that does."""
    lo = paper_pole(case)
    if tilt_tolerates(case, lo, required):
        return lo
    step = 10.0 ** -digits
    p = math.ceil(lo / step) * step
    while p < 0.999 and not tilt_tolerates(case, p, required):
        p = round(p + step, digits)
    return p


def shipped_pole(case: Case) -> float:
    """The tilt pole the case's firmware flies (its ATT_POLE), at the loop period."""
    return _at_loop_period(case.params, case.params["ATT_POLE"])


def _db(x: float) -> str:
    return "none" if math.isinf(x) else f"{x:+.1f}"


def table_markdown(cases: Sequence[Case]) -> str:
    rows = ["| airframe | rate | motor τ | loop | ω_c [rad/s] | GM up [dB] | GM down [dB] | PM [°] "
            "| delay margin [ms] | [samples] | whole samples (eig.) |",
            "|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for c in cases:
        for name, m in case_rows(c):
            rows.append(f"| `{c.airframe}` | {c.rate_hz:g} Hz | {c.plant.motor_tau_s * 1e3:g} ms | {name} "
                        f"| {m.crossover_rad_s:.2f} | {_db(m.gain_up_db)} | {_db(m.gain_down_db)} "
                        f"| {m.phase_deg:.1f} | {m.delay_s * 1e3:.1f} | {m.delay_samples:.2f} | {m.delay_samples_max} |")
    return "\n".join(rows)


def poles_markdown(cases: Sequence[Case], required: int = DELAY_REQUIRED) -> str:
    """Per case: the paper's pole's tilt delay margin, the pole :func:`chosen_pole` chooses, and
    the shipped ATT_POLE with its gains and margins."""
    rows = [f"| airframe | rate | motor τ | paper's 0.9: delay margin [samples] (whole), τ with {required} [s] "
            "| chosen pole at the loop period | → stated for 10 ms | shipped ATT_POLE (as set) | k_φ [N/rad] "
            f"| k_φ̇ [N s/rad] | k_I [N/rad] | delay margin [samples] (whole) | PM [°] | τ with {required} [s] |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for c in cases:
        paper_loop = _tilt(c, paper_pole(c))
        paper = margins(paper_loop)
        pole = chosen_pole(c, required)
        g = tilt_gains_for_pole(c.params, shipped_pole(c))
        loop = firmware_loops(c.params, c.plant, g)[TILT]
        m = margins(loop)
        stated = pole ** (10000 / c.params["VEH_PERIOD_US"])
        rows.append(f"| `{c.airframe}` | {c.rate_hz:g} Hz | {c.plant.motor_tau_s * 1e3:g} ms "
                    f"| {paper.delay_samples:.2f} ({paper.delay_samples_max}), {time_constant_s(paper_loop, required):.2f} "
                    f"| {pole:.4g} | {stated:.4g} | {c.params['ATT_POLE']:.4g} | {g[0]:.4g} | {g[1]:.4g} | {g[2]:.4g} "
                    f"| {m.delay_samples:.2f} ({m.delay_samples_max}) | {m.phase_deg:.1f} "
                    f"| {time_constant_s(loop, required):.2f} |")
    return "\n".join(rows)


def laws_markdown(cases: Sequence[Case], required: int = DELAY_REQUIRED) -> str:
    """Per case and tilt law: its delay margin and whether it tolerates ``required`` samples and
    DELAY_REQUIRED_S of extra delay (:func:`tolerates`: stable and damped, τ <= DECAY_MAX_S)."""
    ms = DELAY_REQUIRED_S * 1e3
    rows = [f"| airframe | rate | motor τ | tilt loop | delay margin [ms] | [samples] | whole samples (eig.) "
            f"| τ with {required} samples [s] | tolerates {required} samples | tolerates {ms:g} ms |",
            "|---|---:|---:|---|---:|---:|---:|---:|---|---|"]
    for c in cases:
        for name, loop in case_loops(c):
            if not is_tilt_law_loop(name):
                continue
            m = margins(loop)
            in_time = round(DELAY_REQUIRED_S / loop.period_s)
            rows.append(f"| `{c.airframe}` | {c.rate_hz:g} Hz | {c.plant.motor_tau_s * 1e3:g} ms | {name} "
                        f"| {m.delay_s * 1e3:.1f} | {m.delay_samples:.2f} | {m.delay_samples_max} "
                        f"| {time_constant_s(loop, required):.2f} | {_yes(tolerates(loop, required))} "
                        f"| {_yes(tolerates(loop, in_time))} ({in_time} samples) |")
    return "\n".join(rows)


def _yes(flag: bool) -> str:
    return "**yes**" if flag else "**no**"


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("scenarios", nargs="*", default=list(SHIPPED),
                    help=f"scenario names or files (default: {' '.join(SHIPPED)})")
    ap.add_argument("--att-pole", type=float, default=None, help="the tilt loops' ATT_POLE instead of the file's")
    ap.add_argument("--poles", action="store_true",
                    help=f"also the tilt poles: the paper's where its tilt loop survives {DELAY_REQUIRED} samples "
                    "of extra delay, else the fastest that does, and the shipped ATT_POLE")
    ap.add_argument("--docs", action="store_true", help=f"rewrite the generated tables of {DOC.name} (shipped cases)")


def render_docs(text: str, cases: Sequence[Case]) -> str:
    """``text`` (docs/control.md) with its generated tables recomputed for ``cases``."""
    from gcs_tools.docgen import _section      # the generated sections' one splicer

    text = _section(text, BEGIN, END, table_markdown(cases))
    text = _section(text, BEGIN_LAWS, END_LAWS, laws_markdown(cases))
    return _section(text, BEGIN_POLES, END_POLES, poles_markdown(cases))


def main(args: argparse.Namespace) -> int:
    if args.docs:
        DOC.write_text(render_docs(DOC.read_text(), [load_case(s) for s in SHIPPED]))
        return 0
    cases = [load_case(s) for s in args.scenarios]
    if args.att_pole is not None:
        cases = [c._replace(params={**c.params, "ATT_POLE": args.att_pole}) for c in cases]
    print(table_markdown(cases))
    print()
    print(laws_markdown(cases))
    if args.poles:
        print()
        print(poles_markdown(cases))
    return 0


if __name__ == "__main__":
    import sys

    parser = argparse.ArgumentParser(prog="python3 -m gcs_tools.margins", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    sys.exit(main(parser.parse_args()))
