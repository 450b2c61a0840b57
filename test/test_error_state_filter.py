"""Error-state filter: lever-arm observation models, robust schemes, bad fixes, Joseph == U-D,
re-acquisition after a jump."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from limu_damping.core.secondary.error_model import ATT, BG, N_STATES, POS, VEL, lla_add_enu
from limu_damping.core.secondary.error_state_filter import ErrorStateFilter

LLA = np.array([np.radians(55.75), np.radians(37.62), 150.0])
P0 = np.concatenate([[100.0] * 3, [1.0] * 3, [1e-4] * 3, [1e-6] * 3, [1e-10] * 3])
ARM = np.array([1.5, -0.4, 1.2])


def test_lever_arm_observations_match_the_geometry():
    q_true = Rotation.from_euler('ZYX', [40.0, 2.0, -3.0], degrees=True)
    dx = np.zeros(N_STATES)
    dx[POS] = [3.0, -2.0, 1.0]
    dx[VEL] = [0.1, -0.2, 0.05]
    dx[ATT] = [2e-3, -1e-3, 5e-3]
    dx[BG] = [1e-4, -2e-4, 3e-4]
    omega_true = np.array([0.1, -0.2, 0.3])
    vel_true = np.array([10.0, 2.0, 0.0])
    c_true = q_true.as_matrix()
    c_hat = (Rotation.from_rotvec(-dx[ATT]) * q_true).as_matrix()
    lla_hat = lla_add_enu(LLA, dx[POS])
    # GPS at the true antenna: position and velocity, no noise
    gps_lla = lla_add_enu(LLA, c_true @ ARM)
    gps_vel = vel_true + c_true @ np.cross(omega_true, ARM)
    kf = ErrorStateFilter(P0, lever_arm_b=ARM, robust={'kind': 'none'})
    rep = kf.update_position(lla_hat, c_hat, gps_lla, [1.0, 1.0, 1.0])
    H = np.zeros((3, N_STATES))
    H[:, POS] = np.eye(3)
    from limu_damping.core.common.earth import skew
    H[:, ATT] = skew(c_hat @ ARM)
    np.testing.assert_allclose(rep.innovation, H @ dx, atol=2e-3)   # second order: |psi|^2 |l|
    kf = ErrorStateFilter(P0, lever_arm_b=ARM, robust={'kind': 'none'})
    rep = kf.update_velocity(vel_true + dx[VEL], c_hat, omega_true + dx[BG], gps_vel, [0.1] * 3)
    Hv = np.zeros((3, N_STATES))
    Hv[:, VEL] = np.eye(3)
    Hv[:, ATT] = skew(c_hat @ np.cross(omega_true + dx[BG], ARM))
    Hv[:, BG] = -c_hat @ skew(ARM)
    np.testing.assert_allclose(rep.innovation, Hv @ dx, atol=1e-5)


def _static_run(kind, form='joseph', outlier_at=(), jump_from=None, seed=2, n=60, **rob):
    rng = np.random.default_rng(seed)
    kf = ErrorStateFilter(P0, form=form, robust={'kind': kind, **rob})
    Phi = np.eye(N_STATES)
    Q = np.diag(np.concatenate([[0.0] * 3, [1e-4] * 3, [0.0] * 9]))
    Phi[POS, VEL] = np.eye(3)
    err = np.array([4.0, -3.0, 2.0])           # the SINS position error the filter must find
    for i in range(n):
        kf.predict(Phi, Q)
        kf.x = Phi @ kf.x
        z_err = err + rng.normal(0, 1.0, 3)
        if i in outlier_at:
            z_err = z_err + [30.0, -30.0, 0.0]
        if jump_from is not None and i >= jump_from:
            z_err = z_err - [100.0, 0.0, 0.0]    # the GPS position really jumped by 100 m
        kf.update_position(lla_add_enu(LLA, z_err), np.eye(3), LLA, [1.0, 1.0, 1.0])
    return kf


def test_robust_schemes_resist_an_outlier():
    clean = _static_run('none')
    plain = _static_run('none', outlier_at=(40,), n=41)
    huber = _static_run('huber', outlier_at=(40,), n=41)
    chi2 = _static_run('chi2', outlier_at=(40,), n=41)
    hampel = _static_run('hampel', outlier_at=(40,), n=41)
    # shift of the estimate caused by the outlier, against the same scheme on clean data
    shift = lambda kf, kind: np.abs(kf.x[POS] - _static_run(kind, n=41).x[POS]).max()  # noqa: E731
    assert shift(plain, 'none') > 0.5              # a 30 m outlier pulls the plain filter
    assert shift(huber, 'huber') < 0.3 * shift(plain, 'none')
    # (the clean run also makes its normal last update, so a rejecting scheme differs by that)
    assert shift(chi2, 'chi2') < 0.3 * shift(plain, 'none') and chi2.counts['pos_rejected'] == 1
    assert shift(hampel, 'hampel') < 0.3 * shift(plain, 'none')  # beta ~ 27 > 8: weight 0
    assert hampel.counts['pos_rejected'] == 1 and huber.counts['pos_rejected'] == 0
    np.testing.assert_allclose(clean.x[POS], [4.0, -3.0, 2.0], atol=0.7)


def test_joseph_equals_ud_on_clean_data():
    a = _static_run('huber', 'joseph')
    b = _static_run('huber', 'ud')
    np.testing.assert_allclose(a.x, b.x, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-6, atol=1e-14)


def test_true_jump_is_reacquired():
    kf = _static_run('chi2', jump_from=30, n=60, max_rejections=5)
    assert kf.counts['reacquisitions'] >= 1
    # after re-acquisition the filter follows the new GPS position (error now 4 - 100 m in E)
    assert kf.x[0] == pytest.approx(-96.0, abs=3.0)
    locked = _static_run('chi2', jump_from=30, n=60, max_rejections=0)
    assert locked.x[0] == pytest.approx(4.0, abs=1.0)   # without the rule it stays locked out


def test_invalid_fixes_are_ignored_and_counted():
    kf = ErrorStateFilter(P0)
    x0, P_before = kf.x.copy(), kf.P.copy()
    for lla, sig, status in [([np.nan, 0.0, 0.0], [1, 1, 1], 0), (LLA, [1, 1, 1], -1),
                             (LLA, [0.0, 1.0, 1.0], 0), (LLA, [np.inf, 1, 1], 0)]:
        rep = kf.update_position(LLA, np.eye(3), lla, sig, status)
        assert not rep.accepted
    rep = kf.update_velocity([0, 0, 0], np.eye(3), [0, 0, 0], [np.nan, 0, 0], [0.1] * 3)
    assert not rep.accepted
    assert kf.counts['pos_invalid'] == 4 and kf.counts['vel_invalid'] == 1
    assert np.array_equal(kf.x, x0) and np.array_equal(kf.P, P_before)
    with pytest.raises(ValueError):
        ErrorStateFilter(np.ones(14))


def test_21_states_gyro_scale_factor_in_the_lever_arm_rate_and_gps_states_after_them():
    from limu_damping.core.common.earth import skew
    from limu_damping.core.secondary.error_model import N_STATES_SF
    q = Rotation.from_euler('ZYX', [40.0, 2.0, -3.0], degrees=True)
    c = q.as_matrix()
    omega_true = np.array([0.1, -0.2, 0.3])
    s_g = np.array([2e-3, -1e-3, 3e-3])
    vel = np.array([10.0, 2.0, 0.0])
    P21 = np.concatenate([P0, [1e-8] * 6])
    kf = ErrorStateFilter(P21, lever_arm_b=ARM, robust={'kind': 'none'}, n_nav=N_STATES_SF)
    rep = kf.update_velocity(vel, c, omega_true * (1.0 + s_g), vel + c @ np.cross(omega_true, ARM),
                             [0.1] * 3)
    # exact: the measured rate is (1 + s) omega, so the antenna velocity error is C (s*omega) x l
    H_sg = -c @ skew(ARM) * omega_true[None, :]
    np.testing.assert_allclose(rep.innovation, H_sg @ s_g, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(rep.innovation, c @ np.cross(s_g * omega_true, ARM), atol=1e-15)
    # 24 states: the GPS error states come after the scale factors (z = dr - e_gps)
    P24 = np.concatenate([[1e-6] * 3, P21[3:], [100.0] * 3])
    kf = ErrorStateFilter(P24, robust={'kind': 'none'}, n_nav=N_STATES_SF)
    z = np.array([2.0, -1.0, 0.5])
    kf.update_position(LLA, c, lla_add_enu(LLA, -z), [0.01] * 3)
    np.testing.assert_allclose(kf.x[21:24], -z, rtol=1e-3)
    assert np.abs(kf.x[:21]).max() < 1e-3
    with pytest.raises(ValueError, match='n_nav'):
        ErrorStateFilter(P0, n_nav=18)
    with pytest.raises(ValueError, match='P0'):
        ErrorStateFilter(P0, n_nav=N_STATES_SF)
