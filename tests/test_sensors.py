"""The realistic sensor models against closed forms: white-noise level and Allan deviation, bias
random walk and Gauss-Markov variance, turn-on bias, scale factor, clipping; the barometer against
the ISA and the hydrostatic slope; the GPS rate, delay, noise and its HIL_GPS fields."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2
from scipy import stats

from simlink.geo import PX4_SITL_HOME, GeoPoint, to_local
from simlink.wire import through_wire
from sitl_plant import atmosphere, baro, gps
from sitl_plant.gps import Gps, GpsFix
from sitl_plant.hil_link import gps_message
from sitl_plant.noise import BLOCK_ROWS, NormalRows, stream_rng
from sitl_plant.triad import Triad, TriadErrors

RATE_HZ = 100.0
DT = 1.0 / RATE_HZ
P_TAIL = 1e-4        # two-sided probability of a chi-square bound failing by chance (fixed seeds: deterministic)


def make_triad(seed=1, noise=0.0, walk=0.0, tau=0.0, turn_on=0.0, scale=(1.0, 1.0, 1.0), full_scale=math.inf,
               period_s=DT, block_rows=BLOCK_ROWS):
    return Triad(TriadErrors(noise, walk, tau, turn_on, scale, full_scale), period_s,
                 NormalRows(stream_rng(seed, 0), 6, block_rows))


def assert_std(samples, sigma):
    """Zero-mean samples have standard deviation ``sigma``: sum of squares / sigma^2 ~ chi2(n)."""
    x = np.asarray(samples, dtype=float).ravel()
    q = float(np.sum(x * x)) / sigma**2
    lo, hi = stats.chi2.ppf(P_TAIL / 2, x.size), stats.chi2.ppf(1 - P_TAIL / 2, x.size)
    assert lo <= q <= hi, f"std {math.sqrt(q / x.size) * sigma:.6g}, expected {sigma:.6g} (n={x.size})"


def readings(t: Triad, n: int, true=(0.0, 0.0, 0.0)) -> np.ndarray:
    return np.array([t.measure(*true) for _ in range(n)])


def test_white_noise_std_is_the_density_times_the_root_of_the_rate():
    density = 1.8665e-4
    r = readings(make_triad(noise=density), 20_000)
    assert_std(r, density * math.sqrt(RATE_HZ))
    assert abs(np.corrcoef(r.T)[0, 1]) < 4 / math.sqrt(len(r))       # axes independent


def allan_deviation(y: np.ndarray, m: int) -> float:
    """Non-overlapping Allan deviation of rate samples ``y`` (rows: samples, columns pooled) at tau = m dt."""
    k = len(y) // m
    means = y[:k * m].reshape(k, m, -1).mean(axis=1)
    return float(np.sqrt(0.5 * np.mean(np.diff(means, axis=0) ** 2)))


def test_allan_deviation_of_the_white_noise_falls_as_one_over_root_tau_from_the_density():
    density = 4e-3
    y = readings(make_triad(seed=3, noise=density), 20_000)
    a01, a1 = allan_deviation(y, 10), allan_deviation(y, 100)
    assert math.log10(a1 / a01) == pytest.approx(-0.5, abs=0.05)         # slope -1/2
    assert a1 == pytest.approx(density / math.sqrt(1.0), rel=0.1)        # ADEV(tau) = N / sqrt(tau)


def test_allan_deviation_of_the_bias_random_walk_rises_as_root_tau():
    walk = 3.8785e-5
    y = readings(make_triad(seed=4, walk=walk, tau=0.0), 100_000)     # 1000 s of bias only
    a1, a10 = allan_deviation(y, 100), allan_deviation(y, 1000)
    assert a10 == pytest.approx(walk * math.sqrt(10.0 / 3.0), rel=0.2)   # ADEV(tau) = K sqrt(tau / 3)
    assert math.log10(a10 / a1) == pytest.approx(0.5, abs=0.1)


@pytest.mark.parametrize("tau", [0.0, 0.5])
def test_bias_variance_grows_as_the_random_walk_or_gauss_markov_closed_form(tau):
    """Over 300 vehicles (900 axes): var b(t) = sigma_b^2 t (tau = 0), sigma_b^2 tau / 2 (1 - exp(-2 t / tau))."""
    walk = 0.006
    triads = [make_triad(seed=s, walk=walk, tau=tau, block_rows=64) for s in range(300)]
    checks = {100: 1.0, 200: 2.0, 400: 4.0}        # sample count -> t [s]
    got = {}
    for k in range(1, 401):
        r = [t.measure(0.0, 0.0, 0.0) for t in triads]
        if k in checks:
            got[k] = r
    for k, t_s in checks.items():
        var = walk**2 * t_s if tau == 0.0 else walk**2 * tau / 2 * (1 - math.exp(-2 * t_s / tau))
        assert_std(got[k], math.sqrt(var))
    if tau == 0.0:   # the root-t growth itself: std at 4 s twice that at 1 s
        assert np.std(got[400]) / np.std(got[100]) == pytest.approx(2.0, rel=0.15)


def test_gauss_markov_bias_decays_with_its_correlation_time():
    """b[k] = phi b[k-1] + e: the lag-one regression gives phi = exp(-dt / tau), the residual the exact
    discrete step sigma_b sqrt(tau / 2 (1 - exp(-2 dt / tau)))."""
    walk, tau, n = 0.006, 0.5, 100_000
    b = readings(make_triad(seed=6, walk=walk, tau=tau), n)
    prev, cur = b[:-1], b[1:]
    phi_hat = float(np.sum(prev * cur) / np.sum(prev * prev))
    phi = math.exp(-DT / tau)
    assert abs(phi_hat - phi) < 5 * math.sqrt((1 - phi**2) / prev.size)
    assert_std(cur - phi * prev, walk * math.sqrt(tau / 2 * (1 - math.exp(-2 * DT / tau))))


def test_turn_on_bias_is_one_draw_per_axis_of_its_sigma_then_constant():
    sigma = 0.0087
    triads = [make_triad(seed=s, turn_on=sigma) for s in range(600)]
    assert_std([t.turn_on_bias for t in triads], sigma)
    t = triads[0]
    for _ in range(50):
        assert t.measure(0.0, 0.0, 0.0) == t.turn_on_bias == t.bias


def test_scale_factor_multiplies_the_true_value():
    t = make_triad(scale=(1.01, 0.98, 1.5))
    assert t.measure(1.0, 2.0, -3.0) == (1.01 * 1.0, 0.98 * 2.0, 1.5 * -3.0)


def test_readings_clip_at_the_full_scale():
    t = make_triad(noise=0.01, full_scale=2.0)
    r = readings(t, 2000, true=(3.0, -5.0, 1.0))
    assert (r[:, 0] == 2.0).all() and (r[:, 1] == -2.0).all()
    assert np.abs(r[:, 2] - 1.0).max() < 0.6 and (np.abs(r) <= 2.0).all()


def test_noise_rows_do_not_depend_on_the_block_size():
    small, big = NormalRows(stream_rng(7, 2), 6, block_rows=7), NormalRows(stream_rng(7, 2), 6, block_rows=1000)
    rows_small = [small.next() for _ in range(50)]
    rows_big = [big.next() for _ in range(50)]
    assert rows_small == rows_big
    child = np.random.SeedSequence(7).spawn(3)[2]              # the documented stream: spawn child k of the seed
    assert rows_big[0] == np.random.default_rng(child).standard_normal(6).tolist()
    assert NormalRows(stream_rng(7, 3), 6).next() != rows_big[0]          # another stream: other values
    assert np.random.default_rng(7).standard_normal(6).tolist() != rows_big[0]   # not the legacy generator


# --- barometer -------------------------------------------------------------------------------------

def test_ideal_barometer_is_the_isa_at_the_true_altitude():
    b = baro.Baro(baro.IDEAL, seed=1, period_s=DT)
    for alt in (488.0, 0.0, 1234.5, -50.0):
        r = b.measure(alt)
        assert r.abs_pressure_hpa == atmosphere.pressure_hpa(alt)
        assert r.pressure_alt_m == pytest.approx(alt, abs=1e-6)
        assert r.temperature_c == atmosphere.temperature_c(alt)


def test_barometer_noise_and_its_pressure_altitude_follow_the_hydrostatic_slope():
    noise_pa, alt = 1.0, 488.0
    b = baro.Baro(baro.BaroConfig(noise_pa=noise_pa, drift_pa_s=0.0), seed=2, period_s=DT)
    r = [b.measure(alt) for _ in range(20_000)]
    p = np.array([x.abs_pressure_hpa for x in r]) * 100.0
    assert_std(p - atmosphere.pressure_pa(alt), noise_pa)
    h = np.array([x.pressure_alt_m for x in r])
    assert h == pytest.approx([atmosphere.altitude_amsl_m_from_pressure_pa(v) for v in p], abs=1e-9)
    # dh/dp = -1 / (rho g), rho = p M / (R T): the altitude noise of 1 Pa is about 8.5 cm at home
    rho = atmosphere.pressure_pa(alt) * atmosphere.MOLAR_MASS_AIR_KG_MOL / (
        atmosphere.GAS_CONSTANT_J_MOL_K * atmosphere.temperature_k(alt))
    assert_std(h - alt, noise_pa / (rho * atmosphere.STANDARD_GRAVITY_M_S2))


def test_barometer_drift_is_linear_in_time():
    b = baro.Baro(baro.BaroConfig(noise_pa=0.0, drift_pa_s=0.5), seed=1, period_s=DT)
    for k in range(1001):
        r = b.measure(488.0)
    assert r.abs_pressure_hpa * 100.0 - atmosphere.pressure_pa(488.0) == pytest.approx(0.5 * 1000 * DT, abs=1e-6)


# --- GPS ---------------------------------------------------------------------------------------------

def fly_gps(cfg, period_us=10_000, seconds=2.0, trajectory=lambda t: ((t, -2 * t, 0.5 * t * t), (1.0, -2.0, t))):
    g = Gps(cfg, seed=5, period_us=period_us)
    fixes = []
    for k in range(round(seconds * 1e6 / period_us) + 1):
        t_us = k * period_us
        pos, vel = trajectory(t_us * 1e-6)
        fix = g.sample(t_us, pos, vel)
        if fix is not None:
            fixes.append(fix)
    return fixes


@pytest.mark.parametrize("rate_hz, period_us", [(10.0, 10_000), (5.0, 10_000), (7.0, 10_000), (10.0, 4_000)])
def test_gps_fixes_come_at_the_first_sample_at_or_after_each_due_time(rate_hz, period_us):
    fixes = fly_gps(gps.IDEAL._replace(rate_hz=rate_hz), period_us=period_us)
    interval_us = round(1e6 / rate_hz)
    want = sorted({math.ceil(k * interval_us / period_us) * period_us for k in range(100)
                   if math.ceil(k * interval_us / period_us) * period_us <= 2_000_000})
    assert [f.time_us for f in fixes] == want


@pytest.mark.parametrize("delay_s", [0.0, 0.03, 0.12])
def test_gps_reports_the_true_state_delay_earlier(delay_s):
    def trajectory(t):
        return (t, -2 * t, 0.5 * t * t), (1.0, -2.0, t)
    fixes = fly_gps(gps.IDEAL._replace(delay_s=delay_s), trajectory=trajectory)
    assert len(fixes) == 21
    for f in fixes:
        pos, vel = trajectory(max(f.time_us * 1e-6 - delay_s, 0.0))
        assert f.position_ned_m == pytest.approx(pos, abs=1e-12) and f.velocity_ned_m_s == pytest.approx(vel, abs=1e-12)


def test_gps_noise_is_white_with_the_configured_std():
    cfg = gps.REALISTIC._replace(rate_hz=50.0)
    fixes = fly_gps(cfg, period_us=20_000, seconds=100.0, trajectory=lambda t: ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    pos = np.array([f.position_ned_m for f in fixes])
    vel = np.array([f.velocity_ned_m_s for f in fixes])
    assert_std(pos[:, :2], cfg.horizontal_noise_m)
    assert_std(pos[:, 2], cfg.vertical_noise_m)
    assert_std(vel[:, :2], cfg.horizontal_velocity_noise_m_s)
    assert_std(vel[:, 2], cfg.vertical_velocity_noise_m_s)
    assert abs(np.corrcoef(pos[1:, 0], pos[:-1, 0])[0, 1]) < 4 / math.sqrt(len(pos))   # white: fix to fix


def test_hil_gps_fields_and_units():
    fix = GpsFix(1_230_000, 3, (12.5, -7.25, -30.0), (3.0, 4.0, -0.5), 0.9, 1.78, 10)
    m = through_wire(gps_message(fix))
    assert m.get_type() == "HIL_GPS" and m.time_usec == 1_230_000 and m.fix_type == 3
    north, east, down = to_local(PX4_SITL_HOME, GeoPoint(m.lat * 1e-7, m.lon * 1e-7, m.alt / 1000.0))
    assert (north, east, down) == pytest.approx((12.5, -7.25, -30.0), abs=0.01)
    assert m.alt == round((PX4_SITL_HOME.alt_m + 30.0) * 1000)
    assert (m.eph, m.epv, m.satellites_visible) == (90, 178, 10)
    assert (m.vn, m.ve, m.vd, m.vel) == (300, 400, -50, 500)
    assert m.cog == round(math.degrees(math.atan2(4.0, 3.0)) * 100)
    for (vn, ve), cog in {(1.0, 1.0): 4500, (-1.0, 0.0): 18000, (0.0, -1.0): 27000, (1.0, -1e-9): 0}.items():
        assert through_wire(gps_message(fix._replace(velocity_ned_m_s=(vn, ve, 0.0)))).cog == cog
    assert m.id == 0 and m.yaw == 0


def test_hil_gps_without_a_fix_has_no_position_and_unknown_accuracy():
    nan3 = (math.nan,) * 3
    m = through_wire(gps_message(GpsFix(10_000, mavlink2.GPS_FIX_TYPE_NO_FIX, nan3, nan3, math.nan, math.nan, 0)))
    assert (m.fix_type, m.lat, m.lon, m.alt, m.vn, m.ve, m.vd, m.satellites_visible) == (1, 0, 0, 0, 0, 0, 0, 0)
    assert m.eph == m.epv == m.vel == m.cog == 65535
