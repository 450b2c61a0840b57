"""15- and 21-state error model: F against a finite-difference Jacobian of the mechanization, Van Loan Q."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from limu_damping.core.common import earth
from limu_damping.core.secondary.error_model import (
    ATT,
    BA,
    BG,
    N_STATES,
    N_STATES_SF,
    POS,
    SA,
    SG,
    VEL,
    NoiseModel,
    augment_gps,
    discretize,
    lla_add_enu,
    lla_remove_error,
    position_error_enu,
    system_matrices,
)
from limu_damping.core.secondary.mechanization import Strapdown

LLA0 = np.array([np.radians(55.75), np.radians(37.62), 200.0])
VEL0 = np.array([15.0, 10.0, 0.5])
Q0 = Rotation.from_euler('ZYX', [35.0, 3.0, -2.0], degrees=True).as_quat()
DT, K, N_SUB, N_MAJOR = 0.01, 10, 10, 20          # 20 major steps of 0.1 s = 2 s
W_B = np.array([0.01, -0.02, 0.05])               # rad/s, body
F_B = np.array([0.5, -0.3, 9.9])                  # m/s^2, body
# perturbation sizes: small enough to stay linear, large enough to beat rounding
STEP = np.array([1.0] * 3 + [0.01] * 3 + [1e-5] * 3 + [1e-3] * 3 + [1e-6] * 3)
# scale factors: 100 ppm (x 9.9 m/s^2 ~ the accelerometer-bias step; x 0.05 rad/s ~ 5e-6 rad/s)
STEP_SF = np.concatenate([STEP, [1e-4] * 6])


def _propagate(dx):
    """Nonlinear mechanization from the reference state perturbed by the error dx (15 or 21 states:
    sensor error = b + s * true, elementwise); returns the solution at every major step."""
    lla = lla_add_enu(LLA0, dx[POS])
    q = (Rotation.from_rotvec(-dx[ATT]) * Rotation.from_quat(Q0)).as_quat()
    sd = Strapdown(lla, VEL0 + dx[VEL], q, minor_per_major=K)
    n = N_MAJOR * K
    s_a, s_g = (dx[SA], dx[SG]) if dx.size == N_STATES_SF else (0.0, 0.0)
    th = np.tile((W_B * (1.0 + s_g) + dx[BG]) * DT, (n, 1))
    dv = np.tile((F_B * (1.0 + s_a) + dx[BA]) * DT, (n, 1))
    return sd.run(th, dv, DT)


def _error(out, ref, n=N_STATES):
    dx = np.zeros(n)
    dx[POS] = position_error_enu(out.lla[-1], ref.lla[-1])
    dx[VEL] = out.vel_n[-1] - ref.vel_n[-1]
    # C_hat = exp(-psi x) C_ref
    dx[ATT] = -(Rotation.from_quat(out.quat_nb[-1]) * Rotation.from_quat(ref.quat_nb[-1]).inv()).as_rotvec()
    return dx


def test_F_matches_finite_difference_jacobian():
    noise = NoiseModel.from_config()
    ref = _propagate(np.zeros(N_STATES))
    # Phi over the run as the product of the discretised F along the reference
    phi = np.eye(N_STATES)
    lla, vel, q = LLA0, VEL0, Q0
    for m in range(N_MAJOR):
        c_nb = Rotation.from_quat(q).as_matrix()
        f_n = c_nb @ F_B
        F, G = system_matrices(lla, vel, c_nb, f_n, noise)
        Phi, _ = discretize(F, G, noise.qc(), K * DT)
        phi = Phi @ phi
        lla, vel, q = ref.lla[m], ref.vel_n[m], ref.quat_nb[m]
    jac = np.zeros((N_STATES, N_STATES))
    for j in range(N_STATES):
        dx = np.zeros(N_STATES)
        dx[j] = STEP[j]
        plus = _error(_propagate(dx), ref)
        dx[j] = -STEP[j]
        minus = _error(_propagate(dx), ref)
        jac[:, j] = (plus - minus) / (2 * STEP[j])
        jac[BA, j] = jac[BG, j] = 0.0
    jac[BA, BA] = jac[BG, BG] = np.eye(3)   # biases are constant inputs of the mechanization
    # compare in units of the perturbation sizes so that every block weighs the same
    scaled_fd = jac * STEP[None, :] / STEP[:, None]
    scaled_model = phi * STEP[None, :] / STEP[:, None]
    err = np.abs(scaled_fd - scaled_model)
    assert err.max() < 1e-3 * np.abs(scaled_model).max()
    # block by block, relative to the block's size (measured worst: 0.5 % for position from gyro
    # drift, a third-order path b_g -> psi -> dv -> dr that the second-order Phi of each 0.1 s step
    # truncates; 0.2 % for the body-fixed bias blocks, C_nb being held over each step)
    for rows in (POS, VEL, ATT):
        for cols in (POS, VEL, ATT, BA, BG):
            size = np.abs(scaled_model[rows, cols]).max()
            if size > 1e-6:
                assert np.abs(err[rows, cols]).max() < 1e-2 * size, (rows, cols)
    # the couplings the theory is about are present and right, not only "small"
    assert jac[4, 6] == pytest.approx(phi[4, 6], rel=1e-3)    # dv_N from psi_E (f_U psi_E)
    assert jac[3, 7] == pytest.approx(phi[3, 7], rel=1e-3)    # dv_E from psi_N (-f_U psi_N)
    assert jac[5, 2] == pytest.approx(phi[5, 2], rel=1e-2)    # vertical channel instability
    assert jac[6, 13] == pytest.approx(phi[6, 13], rel=1e-2)  # psi from gyro drift


def test_F_with_scale_factors_matches_finite_difference_jacobian():
    """21 states: the scale-factor columns C_nb diag(f_b), -C_nb diag(omega_ib_b) against the
    mechanization driven by (1 + s) times the true increments; the 15-state part is unchanged."""
    noise = NoiseModel.from_config()
    n = N_STATES_SF
    ref = _propagate(np.zeros(n))
    phi = np.eye(n)
    lla, vel, q = LLA0, VEL0, Q0
    for m in range(N_MAJOR):
        # attitude at mid-step (the processor uses the epoch mean): the body turns 0.05 rad/s about
        # z, and holding C_nb of the step start costs 3 % of the psi_N <- s_g,z entry
        r0, r1 = Rotation.from_quat(q), Rotation.from_quat(ref.quat_nb[m])
        c_nb = (r0 * Rotation.from_rotvec(0.5 * (r0.inv() * r1).as_rotvec())).as_matrix()
        F, G = system_matrices(lla, vel, c_nb, c_nb @ F_B, noise, c_nb * F_B[None, :],
                               c_nb * W_B[None, :])
        assert F.shape == (n, n) and G.shape == (n, 18)
        F15, _ = system_matrices(lla, vel, c_nb, c_nb @ F_B, noise)
        np.testing.assert_array_equal(F[:N_STATES, :N_STATES], F15)
        Phi, Qd = discretize(F, G, noise.qc(scale_factors=True), K * DT)
        phi = Phi @ phi
        lla, vel, q = ref.lla[m], ref.vel_n[m], ref.quat_nb[m]
    jac = np.zeros((n, n))
    for j in range(n):
        dx = np.zeros(n)
        dx[j] = STEP_SF[j]
        plus = _error(_propagate(dx), ref, n)
        dx[j] = -STEP_SF[j]
        minus = _error(_propagate(dx), ref, n)
        jac[:, j] = (plus - minus) / (2 * STEP_SF[j])
    jac[N_STATES - 6:, :] = 0.0
    jac[N_STATES - 6:, N_STATES - 6:] = np.eye(12)   # sensor errors are constant inputs
    scaled_fd = jac * STEP_SF[None, :] / STEP_SF[:, None]
    scaled_model = phi * STEP_SF[None, :] / STEP_SF[:, None]
    err = np.abs(scaled_fd - scaled_model)
    assert err.max() < 1e-4 * np.abs(scaled_model).max()     # measured 1.5e-6
    # block by block (measured worst 0.4 %: position from gyro drift and gyro scale factor, the
    # third-order path that the second-order Phi of each step truncates)
    for rows in (POS, VEL, ATT):
        for cols in (BA, BG, SA, SG):
            size = np.abs(scaled_model[rows, cols]).max()
            if size > 1e-6:
                assert np.abs(err[rows, cols]).max() < 1e-2 * size, (rows, cols)
    assert jac[5, 17] == pytest.approx(phi[5, 17], rel=1e-3)    # dv_U from s_a z (f_z = 9.9)
    assert abs(phi[5, 17]) > 1.0
    assert jac[8, 20] == pytest.approx(phi[8, 20], rel=1e-2)    # heading from the gyro z scale factor
    assert abs(phi[8, 20]) > 0.01                              # ~ -w_z T c_33 = -0.1 rad per unit


def test_scale_factor_model_shapes_and_bad_input():
    noise = NoiseModel.from_config(accel_sf_rw=1e-7, gyro_sf_rw=2e-7)
    c_nb = Rotation.from_quat(Q0).as_matrix()
    F, G = system_matrices(LLA0, VEL0, c_nb, c_nb @ F_B, noise, c_nb, c_nb)
    qc = noise.qc(scale_factors=True)
    assert qc.shape == (18,) and qc[12] == pytest.approx(1e-14) and qc[15] == pytest.approx(4e-14)
    Fa, Ga, qa = augment_gps(F, G, qc, 60.0, [1.0, 1.0, 2.0])
    assert Fa.shape == (24, 24) and Ga.shape == (24, 21) and qa.shape == (21,)
    Phi, Qd = discretize(Fa, Ga, qa, 1.0)
    assert Qd[SA, SA][0, 0] == pytest.approx(1e-14, rel=1e-6)   # random walk of the scale factor
    assert np.all(np.linalg.eigvalsh(Qd) > -1e-18)
    with pytest.raises(ValueError, match='C_f and C_w'):
        system_matrices(LLA0, VEL0, c_nb, c_nb @ F_B, noise, C_f=c_nb)
    with pytest.raises(ValueError, match='gyro_sf_rw'):
        NoiseModel.from_config(gyro_sf_rw=-1.0)


def test_van_loan_against_series_and_simulation():
    noise = NoiseModel.from_config(accel_vrw=1e-3, gyro_arw=1e-5, accel_bias_sigma=1e-3, gyro_bias_sigma=1e-6,
                       accel_bias_tau=100.0, gyro_bias_tau=100.0, bias_model='gauss_markov')
    c_nb = Rotation.from_quat(Q0).as_matrix()
    F, G = system_matrices(LLA0, VEL0, c_nb, c_nb @ F_B, noise)
    T = 1e-3
    _, Qd = discretize(F, G, noise.qc(), T)
    GQG = (G * noise.qc()) @ G.T
    # short interval: Qd ~ GQG T + (F GQG + GQG F^T) T^2 / 2
    approx = GQG * T + 0.5 * (F @ GQG + GQG @ F.T) * T * T
    np.testing.assert_allclose(Qd, approx, rtol=1e-5, atol=1e-6 * np.abs(approx).max())
    # long interval: composing many short steps gives the same Qd (semigroup property)
    Phi1, Qd1 = discretize(F, G, noise.qc(), 1.0)
    P = np.zeros((N_STATES, N_STATES))
    Phi_s, Qd_s = discretize(F, G, noise.qc(), 0.01)
    for _ in range(100):
        P = Phi_s @ P @ Phi_s.T + Qd_s
    np.testing.assert_allclose(P, Qd1, rtol=1e-4, atol=1e-6 * np.abs(Qd1).max())
    assert np.all(np.linalg.eigvalsh(Qd1) > -1e-18)


def test_position_error_map_roundtrip_and_bad_input():
    dr = np.array([12.0, -7.0, 3.0])
    np.testing.assert_allclose(position_error_enu(lla_add_enu(LLA0, dr), LLA0), dr, rtol=1e-8)
    # agrees with the exact ENU offset to second order (here < 1e-5 m for 14 m)
    np.testing.assert_allclose(earth.lla_to_enu(lla_add_enu(LLA0, dr), LLA0), dr, atol=1e-4)
    with pytest.raises(ValueError):
        discretize(np.zeros((15, 15)), np.zeros((15, 12)), np.ones(12), 0.0)
    with pytest.raises(ValueError):
        NoiseModel.from_config(bias_model='white')


def test_removing_a_kilometre_error_uses_the_true_radii():
    """An open-loop SINS error of ~9 km (0.3 deg/h, Schuler amplitude R eps): the exact inverse of the
    error-state map is needed, the first-order one is off by metres."""
    lla_true = LLA0
    dr = np.array([9000.0, -6000.0, 30.0])
    lla_hat = lla_add_enu(lla_true, dr)           # radii at the true position: the error state's map
    np.testing.assert_allclose(position_error_enu(lla_hat, lla_true), dr, rtol=1e-12)
    back = lla_remove_error(lla_hat, dr)
    assert np.abs(earth.lla_to_enu(back, lla_true)).max() < 1e-3
    naive = lla_add_enu(lla_hat, -dr)
    assert np.abs(earth.lla_to_enu(naive, lla_true)).max() > 1.0
