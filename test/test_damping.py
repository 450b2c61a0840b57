"""Damping modes: in a linear matched model Lambda does not change the corrected solution; adaptive
Lambda honours its safeguards."""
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
        p_prev = cov.diag
        cov.predict(Phi, Qd)
        x, u = damping.propagate(x, Phi, 1.0, p_prev)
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
    p = np.ones(N_STATES)
    d.propagate(x_prev, phi, 1.0, p)
    d.adapt(np.full(N_STATES, 1e3), p, flagged=True)      # robust-flagged epoch: skipped
    np.testing.assert_allclose(d.lam, 0.5)
    d.adapt(np.full(N_STATES, 1e3), p, flagged=False)     # huge: clamped at lambda_max
    np.testing.assert_allclose(d.lam, 0.8)
    d.propagate(x_prev, phi, 1.0, p)
    d.adapt(np.full(N_STATES, -1e3), p, flagged=False)    # negative: clamped at lambda_min
    np.testing.assert_allclose(d.lam, 0.2)
    assert np.all(d.S > 0)
    # |x| < 2 sqrt(P): no information, no change
    d.propagate(np.full(N_STATES, 0.5), phi, 1.0, p)
    d.adapt(np.full(N_STATES, 1e3), p, flagged=False)
    np.testing.assert_allclose(d.lam, 0.2)
    # lambda never above Phi_jj
    d.propagate(x_prev, 0.5 * phi, 1.0, p)
    d.adapt(np.full(N_STATES, 1e3), p, flagged=False)
    assert d.lam.max() <= 0.5 + 1e-12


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
