"""WGS-84 Earth model against published values and independent identities."""
import numpy as np
import pytest

from limu_damping.core.common import earth


def test_normal_gravity_at_equator_and_pole_matches_wgs84():
    # WGS-84 (NIMA TR8350.2): gamma_e = 9.7803253359, gamma_p = 9.8321849378 m/s^2
    assert abs(earth.gravity_magnitude(0.0, 0.0) - 9.7803253359) < 1e-9
    assert abs(earth.gravity_magnitude(np.pi / 2, 0.0) - 9.8321849378) < 1e-9
    # closed-form Somigliana with TR8350.2's k = 0.00193185265241 and e^2 = 0.00669437999013
    lat = np.deg2rad(np.array([10.0, 45.0, 55.75, 80.0]))
    s2 = np.sin(lat) ** 2
    ref = 9.7803253359 * (1 + 0.00193185265241 * s2) / np.sqrt(1 - 0.00669437999013 * s2)
    np.testing.assert_allclose(earth.gravity_magnitude(lat, 0.0), ref, rtol=1e-10)
    g_site = earth.gravity_magnitude(np.deg2rad(55.75), 0.0)
    assert 9.8155 < g_site < 9.8160


def test_free_air_gradient():
    # about -3.086e-6 s^-2 at mid latitudes
    g0 = earth.gravity_magnitude(np.pi / 4, 0.0)
    g1 = earth.gravity_magnitude(np.pi / 4, 1000.0)
    assert abs((g1 - g0) / 1000.0 + 3.086e-6) < 0.01e-6


def test_gravity_vector_points_down():
    g = earth.gravity_n(np.array([0.1, 0.9]), np.array([0.0, 100.0]))
    assert g.shape == (2, 3) and np.all(g[:, :2] == 0.0) and np.all(g[:, 2] < -9.7)


def test_principal_radii():
    r_m, r_n = earth.principal_radii(0.0)
    assert r_n == pytest.approx(earth.A, abs=1e-6)
    assert r_m == pytest.approx(earth.A * (1 - earth.E2), abs=1e-6)
    r_m, r_n = earth.principal_radii(np.pi / 2)
    assert r_m == pytest.approx(earth.A ** 2 / earth.B, abs=1e-5)
    assert r_n == pytest.approx(earth.A ** 2 / earth.B, abs=1e-5)
    assert earth.B == pytest.approx(6356752.314245, abs=1e-6)


def test_earth_rate_and_transport_rate():
    lat = np.deg2rad(55.75)
    w = earth.omega_ie_n(lat)
    assert np.linalg.norm(w) == pytest.approx(7.292115e-5, rel=1e-15)
    assert w[0] == 0.0 and w[2] / w[1] == pytest.approx(np.tan(lat), rel=1e-12)
    # driving north at 10 m/s rotates ENU about -East by v / (R_M + h)
    r_m, r_n = earth.principal_radii(lat)
    w_en = earth.omega_en_n(lat, 100.0, np.array([0.0, 10.0, 0.0]))
    np.testing.assert_allclose(w_en, [-10.0 / (r_m + 100.0), 0.0, 0.0], rtol=1e-15)
    w_en = earth.omega_en_n(lat, 0.0, np.array([10.0, 0.0, 0.0]))
    np.testing.assert_allclose(w_en, [0.0, 10.0 / r_n, 10.0 * np.tan(lat) / r_n], rtol=1e-15)


def test_lla_enu_round_trip_and_lla_rate(rng):
    lla0 = np.array([np.deg2rad(55.75), np.deg2rad(37.62), 150.0])
    enu = rng.uniform(-5000.0, 5000.0, (200, 3))
    back = earth.lla_to_enu(earth.enu_to_lla(enu, lla0), lla0)
    assert np.max(np.abs(back - enu)) < 1e-6
    # a small step along lla_rate lands where ENU says (first order, 1 s at 10 m/s)
    vel = np.array([3.0, 4.0, 0.5])
    lla1 = lla0 + earth.lla_rate(lla0[0], lla0[2], vel) * 1.0
    np.testing.assert_allclose(earth.lla_to_enu(lla1, lla0), vel, atol=1e-5)


def test_skew_is_cross_product(rng):
    a, b = rng.standard_normal((10, 3)), rng.standard_normal((10, 3))
    np.testing.assert_allclose(np.einsum('nij,nj->ni', earth.skew(a), b), np.cross(a, b),
                               atol=1e-15)
