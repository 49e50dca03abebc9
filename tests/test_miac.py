"""Inertia estimation (eqs. 18-21) on the discrete double integrator (17), computed here independently."""
import math

import numpy as np
import pytest

from fc_firmware.control.miac import InertiaEstimator

T, L = 0.01, 0.25


def estimator(**kw):
    args = dict(b0=1.25e-2, p0=100.0, lam=0.99, trace_max=1000.0, u_min_n=0.01, excitation_s=0.2,
                j_min=1e-3, j_max=1.0)
    args.update(kw)
    return InertiaEstimator(T, L, **args)


def drive(est, J, u_seq):
    x = np.zeros(2)
    u_prev = 0.0
    for u in u_seq:
        est.update(x[0], u_prev, 0)
        x = np.array([x[0] + T * x[1] + T * T * L / (2 * J) * u, x[1] + T * L / J * u])
        u_prev = u
    return est


@pytest.mark.parametrize("J", [0.005, 0.01, 0.04, 0.2])
def test_estimates_inertia_from_excited_data(J):
    rng = np.random.default_rng(1)
    est = drive(estimator(), J, rng.normal(0, 0.5, 1000))
    # exact data: only the forgotten prior (weight lambda^n / P0, b0 ten times off) remains
    assert est.inertia == pytest.approx(J, rel=1e-5)
    # paper's initial value: b(0) = 1.25e-2 is 10 % of the true inertia 0.01
    assert estimator().inertia == pytest.approx(T * T * L / 2.5e-2)


def test_gate_skips_updates_without_excitation_and_when_limited():
    est = drive(estimator(), 0.01, [1e-4] * 300)
    assert est.rls.updates == 0 and est.skipped > 0
    est2 = estimator()
    x_u = 0.5
    for k in range(50):
        est2.update(0.0, x_u, 1)                 # input limited: the model does not hold
    assert est2.rls.updates == 0


def test_projection_keeps_estimate_in_bounds():
    est = estimator(j_min=0.008, j_max=0.012)
    est = drive(est, 0.05, np.random.default_rng(2).normal(0, 0.5, 300))
    assert est.inertia == pytest.approx(0.012)
    s = sum(est.theta)
    assert T * T * L / 0.012 <= s * (1 + 1e-12) and s <= T * T * L / 0.008 * (1 + 1e-12)
    assert est.raw_inertia > 0.012           # what the supervisor looks at
    est = drive(estimator(j_min=0.008, j_max=0.012), 0.001, np.random.default_rng(3).normal(0, 0.5, 300))
    assert est.inertia == pytest.approx(0.008)


def test_frozen_estimator_does_not_move():
    est = estimator()
    est.frozen = True
    drive(est, 0.02, np.random.default_rng(4).normal(0, 0.5, 200))
    assert est.inertia == pytest.approx(1e-3) and est.rls.updates == 0
    assert math.isfinite(est.excitation_n)


def test_persistent_excitation_gate_skips_a_regressor_that_excites_b1_plus_b2_only():
    """u(k-1) = u(k-2) (a held input, above MIAC_U_MIN): no information on b1 - b2, so once the
    step's excitation has left the window (MIAC_EXC_S) no update (forgetting would wind the
    covariance up along b1 - b2); the gate off, the trace winds up to its bound."""
    est = drive(estimator(pe_min_n2=1e-8), 0.01, [0.5] * 600)
    updates, trace = est.rls.updates, est.rls.trace
    drive_on(est, 0.01, [0.5] * 400)
    assert est.rls.updates == updates and est.rls.trace == trace and est.skipped >= 400
    wound = drive(estimator(), 0.01, [0.5] * 1000)
    assert wound.rls.trace == pytest.approx(1000.0)
    rng = np.random.default_rng(2)
    assert drive(estimator(pe_min_n2=1e-8), 0.01, rng.normal(0, 0.5, 300)).rls.updates > 250


def drive_on(est, J, u_seq):
    """More held input after :func:`drive` (the state restarts at rest: phi stays 0, y = 0)."""
    for u in u_seq:
        est.update(est._phi[0], u, 0)


def drive_with_gap(est, J, u_seq, skipped_at: int, skipped: int, restart: bool) -> list[float]:
    """:func:`drive`, but the loop does not run on ``skipped`` samples before sample ``skipped_at`` (queued
    behind a newer one and caught up, or stalled): the plant holds the last input over them, the
    estimator never sees them; ``restart``: it is told before the next sample it sees (as the inner
    loop tells it), else it takes that sample as one period after the last. Returns J_hat after each sample."""
    x = np.zeros(2)
    u_prev = 0.0
    j_hat = []

    def advance(x, u):
        return np.array([x[0] + T * x[1] + T * T * L / (2 * J) * u, x[1] + T * L / J * u])

    for k, u in enumerate(u_seq):
        if k == skipped_at:
            for _ in range(skipped):                 # the held input over the skipped intervals
                x = advance(x, u_prev)
            if restart:
                est.restart()
        est.update(x[0], u_prev, 0)
        j_hat.append(est.inertia)
        x = advance(x, u)
        u_prev = u
    return j_hat


@pytest.mark.parametrize("skipped", [1, 3])
def test_a_gap_in_the_samples_restarts_the_regression_and_leaves_the_estimate_where_exact_data_put_it(skipped):
    """Exact data, converged: samples the loop never ran on (the input held over them) move nothing
    once the estimator restarts its history there (no update spans the gap: two samples without one,
    then the regression goes on from samples one period apart); taking the first samples after the
    gap as one period apart, as before, throws the estimate off by percent."""
    J = 0.01
    u_seq = np.random.default_rng(5).normal(0, 0.5, 1300)
    whole = drive(estimator(), J, u_seq[:1000])
    assert whole.inertia == pytest.approx(J, rel=1e-5)       # only the forgotten prior remains
    restarted = estimator()
    j_hat = drive_with_gap(restarted, J, u_seq, 1000, skipped, restart=True)
    assert max(abs(j - J) for j in j_hat[1000:]) <= abs(whole.inertia - J)
    assert restarted.restarts == 1 and restarted.rls.updates == whole.rls.updates + 300 - 2
    spanned = estimator()
    j_spanned = drive_with_gap(spanned, J, u_seq, 1000, skipped, restart=False)
    assert max(abs(j - J) for j in j_spanned[1000:]) > 0.01 * J      # what the restart prevents
    assert spanned.restarts == 0 and spanned.rls.updates == whole.rls.updates + 300
