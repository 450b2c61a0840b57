"""Damping modes: in a linear matched model Lambda does not change the corrected solution; the adaptive
Lambda (eqs 8-11) is the weighted least-squares estimate of criterion (6), converges to the best Lambda
of a scalar system that has one, stays where it is on a matched one, and honours its safeguards."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from limu_damping.core.common.robust.covariance import Covariance
from limu_damping.core.common.robust.influence import RobustScheme
from limu_damping.core.common.robust.update import update_vector
from limu_damping.core.secondary.damping import Damping
from limu_damping.core.secondary.error_model import (
    BG,
    N_STATES,
    POS,
    VEL,
    NoiseModel,
    discretize,
    system_matrices,
)

LLA = np.array([np.radians(55.75), np.radians(37.62), 150.0])


def _linear_run(damping, seed=4, n_epochs=300):
    """Linear matched model: the SINS error dY follows Phi exactly, minus the corrections u."""
    rng = np.random.default_rng(seed)
    noise = NoiseModel.from_config()
    c_nb = Rotation.from_euler('z', 30, degrees=True).as_matrix()
    F, G = system_matrices(LLA, [10.0, 3.0, 0.0], c_nb, c_nb @ [0.2, -0.1, 9.8], noise)
    Phi, Qd = discretize(F, G, noise.qc(), 1.0)
    P0 = np.diag(np.concatenate([[25.0] * 3, [0.01] * 3, [1e-8, 1e-8, 1e-4], [1e-7] * 3, [1e-12] * 3]))
    Lq = np.linalg.cholesky(Qd + 1e-30 * np.eye(N_STATES))
    dY = np.linalg.cholesky(P0) @ rng.standard_normal(N_STATES)
    x = np.zeros(N_STATES)
    cov = Covariance(P0)
    H = np.zeros((6, N_STATES))
    H[:3, POS] = np.eye(3)
    H[3:, VEL] = np.eye(3)
    R = np.array([2.5, 2.5, 4.0, 0.05, 0.05, 0.05]) ** 2
    rob = RobustScheme(kind='none')
    est_err, lams = [], []
    for _ in range(n_epochs):
        w = Lq @ rng.standard_normal(N_STATES)
        v = np.sqrt(R) * rng.standard_normal(6)
        cov.predict(Phi, Qd)
        x, u = damping.propagate(x, Phi, 1.0, cov.diag)
        dY = Phi @ dY + w - u                       # the SINS is corrected by u
        update_vector(x, cov, H, H @ dY + v, R, rob)
        damping.adapt(x, cov.diag, False)
        est_err.append(dY - x)                      # error of the corrected solution Y - x
        lams.append(damping.current_lambda())
    return np.array(est_err), np.array(lams), Phi


@pytest.mark.parametrize('mode', ['full', 'partial', 'adaptive'])
def test_corrected_solution_does_not_depend_on_lambda(mode):
    ref, _, _ = _linear_run(Damping('open_loop'))
    kw = {'lambdas': [0.3, 0.6, 0.8, 0.95, 0.99]} if mode != 'adaptive' else \
        {'lambdas': 0.5, 'lambda_min': 0.05, 'lambda_max': 0.95, 'm_process': 1e-2}
    err, lams, _ = _linear_run(Damping(mode, **kw))
    scale = np.abs(ref).max(axis=0)
    np.testing.assert_allclose(err, ref, rtol=0, atol=1e-7 * scale.max())
    for j in range(N_STATES):
        assert np.abs(err[:, j] - ref[:, j]).max() <= 1e-6 * scale[j] + 1e-15
    if mode == 'adaptive':
        # Lambda moved (it is not identifiable here: it wanders) but stayed inside its clamp
        assert np.ptp(lams, axis=0).max() > 1e-3
        assert lams.min() >= 0.05 - 1e-12 and lams.max() <= 0.95 + 1e-12


def test_full_reset_leaves_nothing_and_open_loop_feeds_nothing():
    Phi = np.eye(N_STATES) + 0.01 * np.random.default_rng(0).standard_normal((N_STATES, N_STATES))
    x = np.arange(1.0, N_STATES + 1)
    xp, u = Damping('full').propagate(x, Phi, 1.0)
    np.testing.assert_allclose(xp, 0.0)
    np.testing.assert_allclose(u, Phi @ x)
    xp, u = Damping('open_loop').propagate(x, Phi, 1.0)
    np.testing.assert_allclose(xp, Phi @ x)
    np.testing.assert_allclose(u, 0.0)
    # partial: lambda per group, scaled to the epoch length, clamped to Phi_jj
    d = Damping('partial', lambdas=[0.5, 0.5, 0.5, 0.9, 1.0], t_ref_s=1.0)
    lam = np.diag(d.lambda_matrix(np.eye(N_STATES), 2.0))
    np.testing.assert_allclose(lam[:3], 0.25)
    np.testing.assert_allclose(lam[9:12], 0.81)
    lam = np.diag(d.lambda_matrix(0.9 * np.eye(N_STATES), 1.0))
    assert lam[BG].max() == pytest.approx(0.9)


def test_adaptive_safeguards():
    d = Damping('adaptive', lambdas=0.5, lambda_min=0.2, lambda_max=0.8, m_process=1.0)
    phi = np.eye(N_STATES)
    x_prev = np.full(N_STATES, 10.0)
    p_prior, p_post = np.full(N_STATES, 2.0), np.ones(N_STATES)     # cov eta = 1
    d.propagate(x_prev, phi, 1.0, p_prior)
    d.adapt(np.full(N_STATES, 1e3), p_post, flagged=True)      # robust-flagged epoch: skipped
    np.testing.assert_allclose(d.lam, 0.5)
    assert d.stats()['flagged_epochs'] == 1
    d.adapt(np.full(N_STATES, 1e3), p_post, flagged=False)     # huge: clamped at lambda_max
    np.testing.assert_allclose(d.lam, 0.8)
    d.propagate(x_prev, phi, 1.0, p_prior)
    d.adapt(np.full(N_STATES, -1e3), p_post, flagged=False)    # negative: clamped at lambda_min
    np.testing.assert_allclose(d.lam, 0.2)
    assert np.all(d.S > 0)
    # |X| < sqrt(cov eta): the regressor is below the regression noise, no change
    d.propagate(np.full(N_STATES, 0.9), phi, 1.0, p_prior)
    d.adapt(np.full(N_STATES, 1e3), p_post, flagged=False)
    np.testing.assert_allclose(d.lam, 0.2)
    # the same regressor with a hundred times less increment noise is information
    d.propagate(np.full(N_STATES, 0.9), phi, 1.0, p_prior)
    d.adapt(np.full(N_STATES, 1e3), p_prior - 0.01, flagged=False)
    np.testing.assert_allclose(d.lam, 0.8)
    # no variance reduction (the measurements say nothing about the state): no change
    d.propagate(x_prev, phi, 1.0, p_prior)
    d.adapt(np.full(N_STATES, -1e3), p_prior, flagged=False)
    np.testing.assert_allclose(d.lam, 0.8)
    assert d.stats()['skipped_epochs'] == [2] * N_STATES
    # lambda never above Phi_jj
    d.propagate(x_prev, 0.5 * phi, 1.0, p_prior)
    d.adapt(np.full(N_STATES, 1e3), p_post, flagged=False)
    assert d.lam.max() <= 0.5 + 1e-12


def test_adaptive_is_the_weighted_least_squares_of_criterion_6():
    """Eqs 8-11 with M = 0 are recursive least squares: on data x_{i/i} = lam* X_i + eta_i with
    cov eta_i = W_i, Lambda equals the batch minimiser of (6) (with the prior S0) to rounding, and lies
    within 3 sigma = 3 sqrt(S) of lam* (S0 small enough that no step reaches the clamp [0, 1])."""
    rng = np.random.default_rng(7)
    n, lam_true = 400, np.linspace(0.3, 0.7, N_STATES)
    s0, lam0 = 0.02, 0.5
    d = Damping('adaptive', lambdas=lam0, s0=s0, m_process=0.0, skip_ratio=0.0)
    X = rng.normal(0.0, 2.0, (n, N_STATES))
    W = rng.uniform(0.5, 2.0, (n, N_STATES))
    y = lam_true * X + np.sqrt(W) * rng.standard_normal((n, N_STATES))
    p_post = np.ones(N_STATES)
    for i in range(n):
        d.propagate(X[i], np.eye(N_STATES), 1.0, p_post + W[i])
        d.adapt(y[i], p_post, False)
    info = 1.0 / s0 + (X * X / W).sum(axis=0)
    batch = (lam0 / s0 + (X * y / W).sum(axis=0)) / info
    np.testing.assert_allclose(d.lam, batch, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d.S, 1.0 / info, rtol=1e-9)
    assert np.all(np.abs(d.lam - lam_true) < 3.0 * np.sqrt(d.S))


def _scalar_loop(a, phi, kappa, lam0, m_process, n=6000, seed=1, fixed=None):
    """15 independent copies of a scalar closed loop, q = r = 1: the SINS error ``D`` evolves as
    ``D <- a D + w - kappa u`` while the filter assumes ``phi`` and feeds back ``u = (phi - Lambda) x``
    (kappa < 1: the correction reaches the SINS only in part). Returns the Lambda trace and the RMS of
    the corrected solution error ``D - x`` after the first 200 epochs."""
    rng = np.random.default_rng(seed)
    m = N_STATES
    d = Damping('partial', lambdas=fixed) if fixed is not None else \
        Damping('adaptive', lambdas=lam0, s0=0.01, m_process=m_process)
    D, x, P = rng.standard_normal(m), np.zeros(m), np.ones(m)
    lams, err2 = np.empty((n, m)), 0.0
    for i in range(n):
        P_prior = phi * phi * P + 1.0
        x, u = d.propagate(x, phi * np.eye(m), 1.0, P_prior)
        D = a * D + rng.standard_normal(m) - kappa * u
        K = P_prior / (P_prior + 1.0)
        x = x + K * (D + rng.standard_normal(m) - x)
        P = (1.0 - K) * P_prior
        d.adapt(x, P, False)
        lams[i] = d.current_lambda()
        if i >= 200:
            err2 += np.mean((D - x) ** 2)
    return lams, np.sqrt(err2 / (n - 200))


@pytest.mark.slow
def test_adaptive_converges_to_the_best_lambda_of_a_mismatched_loop():
    """A random-walk model (phi = 1) of an error that decays (a = 0.95), with a correction that is
    half effective (kappa = 0.5): the remaining error is ``(a - kappa phi + kappa Lambda) x``, which the
    prediction ``Lambda x`` matches only at lam* = (a - kappa phi) / (1 - kappa) = 0.9. There the
    increments are unpredictable from X (the minimum of (6)) and, for this loop, the corrected solution
    is also the most accurate of the fixed Lambdas (measured: RMS 0.7801 at 0.9 against 0.7814 at 0.8,
    0.7811 at 0.95, 0.809 at 0). Started at 0.3 and at 0.99, the recursion (M = 1e-5) ends within 0.03
    of lam* (mean over the 15 copies and the second half of 6000 epochs), every copy within 0.08."""
    lam_star = (0.95 - 0.5 * 1.0) / (1.0 - 0.5)
    for lam0 in (0.3, 0.99):
        lams, _ = _scalar_loop(0.95, 1.0, 0.5, lam0, 1e-5)
        tail = lams[lams.shape[0] // 2:]
        assert abs(tail.mean() - lam_star) < 0.03, (lam0, tail.mean())
        assert np.abs(tail.mean(axis=0) - lam_star).max() < 0.08, (lam0, tail.mean(axis=0))
    rms = {lam: _scalar_loop(0.95, 1.0, 0.5, None, 0.0, fixed=lam, n=3000)[1] for lam in (0.5, 0.9, 1.0)}
    assert rms[0.9] < rms[0.5] and rms[0.9] < rms[1.0]


@pytest.mark.slow
def test_adaptive_stays_put_on_a_matched_loop():
    """Matched loop (a = phi = 1, kappa = 1): the increments are orthogonal to X, Lambda has no drift.
    With M = 0 it is a martingale: its spread over the copies is at most the prior sigma sqrt(S0) = 0.1
    and their mean stays within 3 sigma / sqrt(15) = 0.08 of the start; with M = 1e-4 it wanders (not
    identifiable) but the mean still does not move beyond that band widened by the random walk."""
    lams, _ = _scalar_loop(1.0, 1.0, 1.0, 0.5, 0.0)
    end = lams[-1]
    assert end.std() < 0.1 * 1.2 and abs(end.mean() - 0.5) < 0.08, (end.mean(), end.std())
    lams, _ = _scalar_loop(1.0, 1.0, 1.0, 0.5, 1e-4)
    end = lams[-1]
    assert abs(end.mean() - 0.5) < 3.0 * max(end.std(), 0.1) / np.sqrt(N_STATES), (end.mean(), end.std())
    # the mismatched loop moves the same recursion far beyond that band
    lams, _ = _scalar_loop(0.95, 1.0, 0.5, 0.5, 0.0)
    assert lams[-1].mean() - 0.5 > 0.25


def _lagging_loop(lam0, drift=0.0, grow=0.0, lam_max=0.99, fixed=None, n=2000, seed=1):
    """15 copies of a scalar loop whose filter under-reacts: it models a random walk (q = r = 1) of an
    error ``D`` that also drifts by ``drift`` per epoch and grows by ``grow D^3 / (1 + D^2)`` (as
    modelled while small, by ``1 + grow`` per epoch once large); the correction works as modelled.
    Returns the Lambda trace, the corrected-solution error ``D - x``, the regressors
    ``X = x_{i-1/i-1}`` and the increments ``eta = x_{i/i} - x_{i/i-1}``."""
    rng = np.random.default_rng(seed)
    m = N_STATES
    d = Damping('partial', lambdas=fixed) if fixed is not None else \
        Damping('adaptive', lambdas=lam0, s0=0.01, m_process=1e-4, lambda_max=lam_max)
    D, x, P = np.zeros(m), np.zeros(m), np.ones(m)
    lams, err, X, eta = (np.empty((n, m)) for _ in range(4))
    for i in range(n):
        P_prior = P + 1.0
        X[i] = x
        x, u = d.propagate(x, np.eye(m), 1.0, P_prior)
        x_prior = x
        D = D + drift + grow * D ** 3 / (1.0 + D * D) + rng.standard_normal(m) - u
        K = P_prior / (P_prior + 1.0)
        x = x + K * (D + rng.standard_normal(m) - x)
        P = (1.0 - K) * P_prior
        eta[i] = x - x_prior
        d.adapt(x, P, False)
        lams[i], err[i] = d.current_lambda(), D - x
    return lams, err, X, eta


def test_adaptive_lambda_climbs_on_increments_that_no_lambda_makes_unpredictable():
    """An unmodelled drift of 0.5 per epoch: the filter under-reacts and its increments keep their
    sign. In this linear loop the increments and the corrected solution do not depend on Lambda (to
    rounding), yet the regressor ``X = sum_k Lambda^k eta_{i-1-k}`` accumulates them: eq 11's score
    ``sum X eta / sum X^2`` is positive at every Lambda (measured 0.19 at 0, 0.21 at 0.5, 0.08 at
    0.9), so the recursion has no fixed point and climbs to its clamp 0.99 from 0 and from 0.5
    (measured 0.988 both; the matched loop stays at 0.5 within its spread)."""
    runs = {lam: _lagging_loop(None, drift=0.5, fixed=lam) for lam in (0.0, 0.5, 0.9)}
    for lam, (_, err, X, eta) in runs.items():
        np.testing.assert_allclose(err, runs[0.0][1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(eta, runs[0.0][3], rtol=0, atol=1e-12)
        slope = (X[200:] * eta[200:]).sum() / (X[200:] ** 2).sum()
        assert slope > 0.05, (lam, slope)
    for lam0 in (0.0, 0.5):
        end = _lagging_loop(lam0, drift=0.5)[0][-1]
        assert end.mean() > 0.95 and end.min() > 0.9, (lam0, end)


def test_adaptive_lambda_leaves_full_feedback_where_full_feedback_navigates_best():
    """An error that grows faster than modelled once large (grow 0.05): what is not fed back grows,
    so full feedback gives the smallest corrected-solution RMS (measured 0.7907 at Lambda 0, 0.7912
    at 0.5, 0.7965 at 0.9; at 0.99 the loop diverges, hence the clamp 0.9 here). The increments are
    predictable from X in the sign of X, so the recursion raises Lambda: from 0.5 to 0.78 and from 0
    to 0.73 (mean of the 15 copies at the end; the matched loop's mean stays within 0.08 of its
    start), and navigates worse than full feedback (RMS 0.7941 from 0.5)."""
    rms = {lam: np.sqrt(np.mean(_lagging_loop(None, grow=0.05, fixed=lam)[1][200:] ** 2))
           for lam in (0.0, 0.5, 0.9)}
    assert rms[0.0] < rms[0.5] < rms[0.9], rms
    lams, err, _, _ = _lagging_loop(0.5, grow=0.05, lam_max=0.9)
    assert lams[-1].mean() > 0.65, lams[-1].mean()
    assert np.sqrt(np.mean(err[200:] ** 2)) > rms[0.0] * 1.002
    assert _lagging_loop(0.0, grow=0.05, lam_max=0.9)[0][-1].mean() > 0.5


def test_bad_parameters():
    with pytest.raises(ValueError):
        Damping('half')
    with pytest.raises(ValueError):
        Damping('partial', lambdas=[0.1, 0.2])
    with pytest.raises(ValueError):
        Damping('adaptive', lambda_min=0.9, lambda_max=0.1)


def test_21_state_groups_and_gps_states_not_fed_back():
    """21 states: 5 group values give the scale factors the bias values, 7 set them; the 3 GPS error
    states after them are never fed back."""
    d = Damping('partial', lambdas=[0.1, 0.2, 0.3, 0.4, 0.5], n_states=21)
    np.testing.assert_allclose(d.lambda0, np.repeat([0.1, 0.2, 0.3, 0.4, 0.5, 0.4, 0.5], 3))
    d = Damping('partial', lambdas=[0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7], n_states=21)
    np.testing.assert_allclose(d.lambda0[15:], np.repeat([0.6, 0.7], 3))
    assert d.current_lambda().shape == (21,) and Damping('full', n_states=21).current_lambda().shape == (21,)
    Phi = np.eye(24) + 0.01 * np.random.default_rng(1).standard_normal((24, 24))
    Phi[21:, :21] = Phi[:21, 21:] = 0.0                           # GPS errors: their own dynamics
    x = np.arange(1.0, 25.0)
    xp, u = d.propagate(x, Phi, 1.0)
    np.testing.assert_allclose(u[21:], 0.0)                      # GPS states: open loop
    np.testing.assert_allclose(xp + u, Phi @ x)                  # nothing lost, nothing added
    np.testing.assert_allclose(xp[15:18], 0.6 * x[15:18])        # Lambda x for the scale factors
    xp, u = Damping('full', n_states=21).propagate(x, Phi, 1.0)
    np.testing.assert_allclose(xp[:21], 0.0)
    with pytest.raises(ValueError, match='7'):
        Damping('partial', lambdas=[0.1] * 6, n_states=21)
    with pytest.raises(ValueError, match='n_states'):
        Damping('full', n_states=18)
    with pytest.raises(ValueError, match='feeds back 21'):
        Damping('full', n_states=21).propagate(np.ones(15), np.eye(15), 1.0)
    with pytest.raises(ValueError):
        Damping('partial', lambdas=[0.1] * 7)                    # 7 groups need the 21-state model
