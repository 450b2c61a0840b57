"""TRIAD: the primary pair matched exactly, the secondary one optimal about it (the Wahba solution with
an infinite weight on the primary pair), on any scipy."""
import numpy as np
import pytest
import scipy
from scipy.spatial.transform import Rotation

from limu_damping.core.common import earth
from limu_damping.core.common.attitude import triad


def _pairs(rng, n):
    """Gravity / Earth-rate pairs at random latitudes and attitudes, body vectors with sensor noise."""
    for _ in range(n):
        lat = rng.uniform(-1.4, 1.4)
        C_nb = Rotation.random(random_state=rng)
        f_n, w_n = -earth.gravity_n(lat, 0.0), earth.omega_ie_n(lat)
        f_b = C_nb.inv().apply(f_n) + rng.normal(0.0, 1e-3, 3)
        w_b = C_nb.inv().apply(w_n) + rng.normal(0.0, 1e-7, 3)
        yield C_nb, f_n, w_n, f_b, w_b


def _unit(v):
    return v / np.linalg.norm(v)


def test_error_free_pairs_give_the_attitude():
    rng = np.random.default_rng(11)
    for C_nb, f_n, w_n, _, _ in _pairs(rng, 200):
        C = triad(f_n, w_n, C_nb.inv().apply(f_n), C_nb.inv().apply(w_n))
        assert (Rotation.from_matrix(C) * C_nb.inv()).magnitude() < 1e-13


def test_primary_exact_secondary_optimal_about_it():
    rng = np.random.default_rng(12)
    for _, f_n, w_n, f_b, w_b in _pairs(rng, 200):
        C = triad(f_n, w_n, f_b, w_b)
        np.testing.assert_allclose(C @ C.T, np.eye(3), atol=1e-15)
        assert np.linalg.det(C) == pytest.approx(1.0, abs=1e-15)
        u = _unit(f_n)
        assert np.linalg.norm(np.cross(_unit(C @ f_b), u)) < 1e-15
        # any other rotation about the primary direction fits the secondary pair worse
        misfit = [np.linalg.norm(Rotation.from_rotvec(a * u).apply(C @ w_b) - w_n)
                  for a in (-1e-6, 0.0, 1e-6)]
        assert misfit[1] < misfit[0] and misfit[1] < misfit[2]


def test_same_as_scipy_align_vectors_with_an_infinite_weight():
    if tuple(int(p) for p in scipy.__version__.split('.')[:2]) < (1, 12):
        pytest.skip(f'infinite weights in align_vectors need scipy >= 1.12, this is {scipy.__version__}')
    rng = np.random.default_rng(13)
    worst = 0.0
    for _, f_n, w_n, f_b, w_b in _pairs(rng, 500):
        ref, _ = Rotation.align_vectors([f_n, w_n], [f_b, w_b], weights=[np.inf, 1.0])
        worst = max(worst, (Rotation.from_matrix(triad(f_n, w_n, f_b, w_b)) * ref.inv()).magnitude())
    assert worst < 1e-12          # measured 6e-14 rad: scipy's own rounding (its primary residual)


def test_parallel_vectors_are_refused():
    with pytest.raises(ValueError, match='parallel'):
        triad([0.0, 0.0, 1.0], [0.0, 0.0, 2.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    with pytest.raises(ValueError, match='parallel'):
        triad([0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0])
