"""Robust sequential update: Joseph vs U-D equivalence, U-D numerical robustness, influence functions,
scale guard and re-acquisition."""
import numpy as np
import pytest

from limu_damping.core.common.robust.covariance import Covariance, ud_factor
from limu_damping.core.common.robust.influence import (
    Huber,
    InfluenceFunction,
    RobustScheme,
    influence_kinds,
    register_influence,
)
from limu_damping.core.common.robust.update import scalar_update, update_vector


def _random_system(rng, n):
    A = rng.standard_normal((n, n))
    P0 = A @ A.T + n * np.eye(n)
    Phi = np.eye(n) + 0.05 * rng.standard_normal((n, n))
    B = rng.standard_normal((n, n))
    Q = 0.01 * (B @ B.T)
    return P0, Phi, Q


@pytest.mark.parametrize('n', [2, 6, 15])
def test_joseph_and_ud_agree_on_clean_data(n):
    rng = np.random.default_rng(7)
    P0, Phi, Q = _random_system(rng, n)
    cj, cu = Covariance(P0, 'joseph'), Covariance(P0, 'ud')
    xj, xu = np.zeros(n), np.zeros(n)
    rj, ru = RobustScheme('huber'), RobustScheme('huber')
    for _ in range(30):
        cj.predict(Phi, Q if _ % 2 else np.diag(np.diag(Q)))   # full and diagonal Q paths
        cu.predict(Phi, Q if _ % 2 else np.diag(np.diag(Q)))
        xj, xu = Phi @ xj, Phi @ xu
        for _k in range(3):
            h = rng.standard_normal(n)
            z = rng.standard_normal() * 3.0
            r = 0.5 + rng.random()
            a = scalar_update(xj, cj, h, z, r, rj)
            b = scalar_update(xu, cu, h, z, r, ru)
            assert a.weight == pytest.approx(b.weight, rel=1e-12, abs=1e-12)
    scale = np.max(np.abs(cj.P))
    assert np.max(np.abs(cj.P - cu.P)) < 1e-10 * scale
    assert np.max(np.abs(xj - xu)) < 1e-10 * max(1.0, np.max(np.abs(xj)))


def test_ud_factor_roundtrip_and_singular():
    rng = np.random.default_rng(1)
    A = rng.standard_normal((5, 3))
    P = A @ A.T                                   # rank 3
    U, d = ud_factor(P)
    assert np.allclose(np.triu(U), U) and np.allclose(np.diag(U), 1.0)
    assert np.all(d >= -1e-12)
    assert np.allclose((U * d) @ U.T, P, atol=1e-10)


def _plain_update(P, h, r):
    Ph = P @ h
    K = Ph / (h @ Ph + r)
    return P - np.outer(K, h) @ P


def test_ud_stays_positive_definite_where_plain_update_fails():
    # Classic ill-conditioned case (Grewal & Andrews, Kalman Filtering, ex. 6.2): 1 + delta^2 == 1 in
    # double precision, two nearly collinear, very accurate measurements.
    delta = 1e-9
    P0 = np.eye(3)
    hs = [np.array([1.0, 1.0, 1.0]), np.array([1.0, 1.0, 1.0 + delta])]
    r = delta ** 2
    P_plain = P0.copy()
    for h in hs:
        P_plain = _plain_update(P_plain, h, r)
    cu = Covariance(P0, 'ud')
    for h in hs:
        cu.kalman_update(h, r)
    # the plain update loses definiteness (a non-positive diagonal or eigenvalue)
    assert np.min(np.linalg.eigvalsh(0.5 * (P_plain + P_plain.T))) <= 0.0 or np.min(np.diag(P_plain)) <= 0
    # U-D keeps strictly positive factors (P = U D U^T is positive definite by construction) and its P
    # matches the exact posterior, computed here in rational arithmetic
    assert np.all(cu._d > 0.0)
    P_exact = _exact_posterior(delta)
    assert np.max(np.abs(cu.P - P_exact)) < 1e-6
    assert np.max(np.abs(P_plain - P_exact)) > 1e-3        # ... while the plain update is far off


def _exact_posterior(delta):
    from fractions import Fraction as Fr
    d = Fr(delta)
    P = [[Fr(int(i == j)) for j in range(3)] for i in range(3)]
    for h in ([Fr(1)] * 3, [Fr(1), Fr(1), 1 + d]):
        Ph = [sum(P[i][k] * h[k] for k in range(3)) for i in range(3)]
        s = sum(h[i] * Ph[i] for i in range(3)) + d * d
        P = [[P[i][j] - Ph[i] * Ph[j] / s for j in range(3)] for i in range(3)]
    return np.array([[float(v) for v in row] for row in P])


def test_huber_weight_and_update_size():
    rob = RobustScheme('huber', c=1.345, max_rejections=0)
    assert rob.weight(0.0) == 1.0 and rob.weight(1.3) == 1.0
    assert rob.weight(-4.0) == pytest.approx(1.345 / 4.0)
    P = np.array([[4.0]])
    for z, expect_w in ((1.0, 1.0), (30.0, 1.345 * np.sqrt(5.0) / 30.0)):
        cov, x = Covariance(P, 'joseph'), np.zeros(1)
        res = scalar_update(x, cov, [1.0], z, 1.0, rob)
        alpha = np.sqrt(5.0)
        assert res.beta == pytest.approx(z / alpha)
        assert res.weight == pytest.approx(expect_w)
        # x moves by (P h / alpha) psi(beta): bounded influence for the outlier
        assert x[0] == pytest.approx(4.0 / alpha * rob.psi(z / alpha))
        assert cov.P[0, 0] == pytest.approx(4.0 - expect_w * 16.0 / 5.0)


def test_hampel_and_chi2_reject_gross_outliers():
    ham = RobustScheme('hampel', hampel=(2, 4, 8))
    assert ham.psi(1.5) == 1.5 and ham.psi(3.0) == 2.0
    assert ham.psi(6.0) == pytest.approx(1.0) and ham.psi(-9.0) == 0.0
    chi = RobustScheme('chi2', chi2_gate=9.0)
    for rob in (ham, chi):
        cov, x = Covariance(np.eye(2), 'ud'), np.zeros(2)
        res = scalar_update(x, cov, [1.0, 0.0], 100.0, 1.0, rob)
        assert res.rejected and res.outlier and res.weight == 0.0
        assert np.all(x == 0.0) and np.allclose(cov.P, np.eye(2))
    with pytest.raises(ValueError):
        RobustScheme('bogus')


def test_update_vector_matches_batch_kalman_with_correlated_R():
    rng = np.random.default_rng(3)
    n, m = 5, 3
    P0, _, _ = _random_system(rng, n)
    H = rng.standard_normal((m, n))
    B = rng.standard_normal((m, m))
    R = B @ B.T + np.eye(m)
    z = rng.standard_normal(m)
    for form in ('joseph', 'ud'):
        x, cov = np.zeros(n), Covariance(P0, form)
        update_vector(x, cov, H, z, R, RobustScheme('none'))
        S = H @ P0 @ H.T + R
        K = P0 @ H.T @ np.linalg.inv(S)
        assert np.allclose(x, K @ z, rtol=1e-10, atol=1e-12)
        assert np.allclose(cov.P, P0 - K @ H @ P0, rtol=1e-9, atol=1e-10)


def test_reacquisition_after_true_jump():
    rng = np.random.default_rng(11)
    sigma = 1.0
    z = rng.normal(0.0, sigma, 400)
    z[200:] += 40.0                                   # a real step of 40 sigma
    out = {}
    for limit in (0, 5):
        rob = RobustScheme('chi2', chi2_gate=9.0, max_rejections=limit)
        x, cov = np.zeros(1), Covariance([[100.0]], 'ud')
        trace = []
        for k in range(400):
            cov.predict([[1.0]], [[1e-6]])          # random constant: P gets small
            scalar_update(x, cov, [1.0], z[k], sigma ** 2, rob)
            trace.append(x[0])
        out[limit] = (np.array(trace), rob)
    locked, rob0 = out[0]
    assert abs(locked[-1]) < 0.5 and rob0.n_reacquisitions == 0          # locked out without the rule
    tr, rob5 = out[5]
    assert rob5.n_reacquisitions == 1
    assert abs(tr[-1] - 40.0) < 0.5                                      # re-acquired the new level
    assert np.all(np.abs(tr[215:] - 40.0) < 1.5)                          # within ~10 samples of the jump


def test_mad_scale_guard_keeps_overconfident_filter_updating():
    # r is stated 5x too small (sigma): without the guard a chi2 gate rejects a third of good data
    rng = np.random.default_rng(5)
    z = rng.normal(0.0, 5.0, 600)
    rates = {}
    for window in (0, 31):
        rob = RobustScheme('chi2', chi2_gate=9.0, max_rejections=0, mad_window=window)
        x, cov = np.zeros(1), Covariance([[1e4]], 'joseph')
        rej = 0
        for k in range(600):
            cov.predict([[1.0]], [[0.0]])
            rej += scalar_update(x, cov, [1.0], z[k], 1.0, rob).rejected
        rates[window] = rej / 600
    assert rates[0] > 0.3
    assert rates[31] < 0.05
    # with the right r the guard stays idle: the filter is untouched
    rob = RobustScheme('huber', mad_window=31)
    scales = []
    for _ in range(600):
        scalar_update(np.zeros(1), Covariance([[1.0]], 'joseph'), [1.0], rng.normal(0, np.sqrt(2.0)), 1.0,
                      rob)
        scales.append(rob.scale())
    assert np.mean(np.array(scales) == 1.0) > 0.98


def test_mad_window_sorted_mirror_gives_the_median_of_the_window():
    # the scale guard keeps its window sorted on insertion; its median must be numpy's over the
    # last mad_window values at every step, through evictions, ties, a clear and an even window
    rng = np.random.default_rng(7)
    for window in (31, 4):
        rob = RobustScheme('huber', mad_window=window, mad_trigger=0.0)
        values = np.abs(rng.standard_normal(400)) * 3.0
        values[50:60] = 1.25                                  # ties
        for i, v in enumerate(values):
            if i == 200:
                rob.clear_abs_beta()
            rob.push_abs_beta(float(v))
            recent = values[max(200 if i >= 200 else 0, i - window + 1):i + 1]
            assert list(rob._abs_beta) == recent.tolist()
            if recent.size == window:
                assert rob.scale() == 1.482602218505602 * float(np.median(recent))
            else:
                assert rob.scale() == 1.0


def test_an_influence_function_plugs_in_by_name():
    # a loss implements psi and is registered under a name: a scheme of that kind uses it, with the
    # guards of every kind (MAD scale, outlier runs); here Huber's psi written out anew, which must
    # give the built-in Huber's updates, and a Cauchy loss, which must weight down a large
    # innovation more than Huber does
    class HuberAgain(InfluenceFunction):
        def __init__(self, c):
            self.c = c

        def psi(self, beta):
            return float(np.clip(beta, -self.c, self.c))

    class Cauchy(InfluenceFunction):
        def __init__(self, c):
            self.c = c

        def psi(self, beta):
            return beta / (1.0 + (beta / self.c) ** 2)

    register_influence('huber_again', lambda s: HuberAgain(s.c))
    register_influence('cauchy', lambda s: Cauchy(2.385))
    assert {'huber_again', 'cauchy'} <= set(influence_kinds())
    with pytest.raises(ValueError):
        register_influence('huber', lambda s: HuberAgain(s.c))
    rng = np.random.default_rng(5)
    P0, Phi, Q = _random_system(rng, 4)
    runs = {}
    for kind in ('huber', 'huber_again', 'cauchy'):
        cov, x, rob = Covariance(P0, 'joseph'), np.zeros(4), RobustScheme(kind, mad_window=7)
        rng = np.random.default_rng(9)
        ws = []
        for _ in range(40):
            cov.predict(Phi, Q)
            x = Phi @ x
            h = rng.standard_normal(4)
            z = rng.standard_normal() * (20.0 if rng.random() < 0.2 else 1.0)
            ws.append(scalar_update(x, cov, h, z, 1.0, rob).weight)
        runs[kind] = (x.copy(), cov.P.copy(), np.array(ws), rob.n_outliers)
    assert isinstance(RobustScheme('huber').influence, Huber)
    hx, hP, hw, hn = runs['huber']
    ax, aP, aw, an = runs['huber_again']
    np.testing.assert_allclose(ax, hx, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(aP, hP, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(aw, hw, rtol=1e-12) and an == hn
    cw = runs['cauchy'][2]
    assert np.all(cw <= 1.0) and np.any(cw < hw - 0.05)       # redescending: outliers count less
