"""Stationary alignment: exact on error-free data, the sensor-limited errors of the theory otherwise."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from limu_damping.core.common import earth
from limu_damping.core.secondary.alignment import (
    StationaryAligner,
    align_stationary,
    attitude_from_euler,
    euler_from_quat,
)
from limu_damping.core.secondary.mechanization import stationary_increments

LAT, H = np.radians(55.75), 150.0
LLA = np.array([LAT, np.radians(37.62), H])
DT = 0.01


def _psi(q_hat, q_true):
    """ENU attitude error: C_hat = exp(-psi x) C_true."""
    return -(Rotation.from_quat(q_hat) * Rotation.from_quat(q_true).inv()).as_rotvec()


def test_error_free_alignment_is_exact():
    q = attitude_from_euler(0.02, -0.01, np.radians(123.0))
    th, dv = stationary_increments(LLA, q, DT, 6000)
    res = align_stationary(th, dv, DT, LAT, H)
    assert np.abs(_psi(res.quat_nb, q)).max() < 1e-9
    assert res.stationary and res.duration_s == pytest.approx(60.0)
    np.testing.assert_allclose(euler_from_quat(q), [0.02, -0.01, np.radians(123.0)], atol=1e-12)


def _biased_alignment(q, b_a, eps):
    th, dv = stationary_increments(LLA, q, DT, 6000)
    th += eps * DT
    dv += b_a * DT
    return align_stationary(th, dv, DT, LAT, H)


def test_bias_and_drift_give_the_theoretical_errors():
    """First-order theory, checked with errors small enough for it to hold (second-order terms of a
    0.03 rad heading error reach a few % of the tilt), then the grade's own numbers."""
    q = attitude_from_euler(0.01, 0.02, np.radians(-70.0))
    c_nb = Rotation.from_quat(q).as_matrix()
    b_a = np.array([5e-6, -4e-6, 3e-6]) * 9.80665                # body
    eps = np.radians([0.03, -0.02, 0.01]) / 3600.0               # body
    psi = _psi(_biased_alignment(q, b_a, eps).quat_nb, q)
    g = float(earth.gravity_magnitude(LAT, H))
    b_n, eps_n = c_nb @ b_a, c_nb @ eps
    expect_n = b_n[0] / g
    expect_e = -b_n[1] / g
    expect_u = np.tan(LAT) * expect_n - eps_n[0] / (earth.OMEGA_IE * np.cos(LAT))
    assert psi[0] == pytest.approx(expect_e, rel=1e-2)
    assert psi[1] == pytest.approx(expect_n, rel=1e-2)
    assert psi[2] == pytest.approx(expect_u, rel=1e-2)
    # the LIMU's grade (50 ug, 0.3 deg/h): ~10 arcsec of tilt but degrees of heading
    psi = _psi(_biased_alignment(q, b_a * 10, eps * 10).quat_nb, q)
    assert np.degrees(np.abs(psi[:2])).max() * 3600 < 15.0
    assert 0.5 < np.degrees(abs(psi[2])) < 5.0


def test_noise_only_heading_error_matches_predicted_sigma():
    """ARW/VRW only (no bias): heading errors over seeds have the predicted sigma (+-35 %, 20 seeds)."""
    q = attitude_from_euler(0.0, 0.0, 0.3)
    arw = np.radians(0.003) / 60.0
    vrw = 20e-6 * 9.80665
    errs = []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        th, dv = stationary_increments(LLA, q, DT, 6000)
        th += rng.standard_normal(th.shape) * arw * np.sqrt(DT)
        dv += rng.standard_normal(dv.shape) * vrw * np.sqrt(DT)
        res = align_stationary(th, dv, DT, LAT, H, accel_bias_sigma=0.0, gyro_bias_sigma=0.0,
                               accel_vrw=vrw, gyro_arw=arw)
        errs.append(_psi(res.quat_nb, q)[2])
    ratio = np.sqrt(np.mean(np.square(errs))) / res.sigma_heading_rad
    assert 0.65 < ratio < 1.35


def test_streaming_equals_batch_and_motion_is_detected():
    q = attitude_from_euler(0.0, 0.0, 1.0)
    th, dv = stationary_increments(LLA, q, DT, 3000)
    rng = np.random.default_rng(1)
    th += rng.normal(0, 1e-7, th.shape)
    batch = align_stationary(th, dv, DT, LAT, H)
    stream = StationaryAligner(LAT, H)
    for a in range(0, 3000, 37):
        stream.add(th[a:a + 37], dv[a:a + 37], DT)
    assert np.array_equal(stream.result().quat_nb, batch.quat_nb) or \
        np.abs(_psi(stream.result().quat_nb, batch.quat_nb)).max() < 1e-14
    # someone pushes the vehicle for 1 s
    dv[1500:1600, 0] += 0.5 * DT
    moved = align_stationary(th, dv, DT, LAT, H)
    assert not moved.stationary and batch.stationary
    with pytest.raises(ValueError):
        StationaryAligner(LAT).result()
    with pytest.raises(ValueError):
        StationaryAligner(np.radians(90.0))
