"""Re-acquisition after a run of GPS outliers: the robust filter widens only the states the
persistent disagreement is about (:mod:`limu_damping.core.secondary.error_state_filter`, module docstring).

* unit level: the two widening rules of :func:`~limu_damping.core.common.robust.update.widen` (a jump of the
  states seen by the row, sized so the innovation is a one-sigma event; a congruence scaling of a
  subset), Joseph == U-D, the same-sign run rule, and which rule the error-state filter picks;
* vehicle level (one 240 s simulation,
  :class:`~limu_damping.core.secondary.processor.SecondaryProcessor` on the simulated IMU, no
  primary): a 20 m GPS step of 20 s is absorbed by the GPS error states and the error stays at the
  clean run's level (scaling all of P x100 instead overshoots to ~60 m); a genuine
  large INS error (60 s outage with an unmodelled gyro bias: ~34 m, heading 7 deg) is re-acquired
  within 2 s of the GPS return and stays within 1.5 m of the clean run; 3 % of 30 m outliers are
  each down-weighted and never re-acquired.

Six 240 s runs: ~15 s on an unloaded machine (~45 s under heavy load), the slowest test of the file
being the module fixture's simulation and clean run.
"""
import dataclasses

import numpy as np
import pytest

from limu_damping.core.common.robust.covariance import Covariance
from limu_damping.core.common.robust.influence import RobustScheme
from limu_damping.core.common.robust.update import Reacquisition, scalar_update, widen
from limu_damping.core.secondary.error_model import (
    N_STATES,
    POS,
    VEL,
    gps_slice,
    lla_add_enu,
    position_error_enu,
)
from limu_damping.core.secondary.error_state_filter import ErrorStateFilter

S = 1_000_000_000


# ------------------------------------------------------------------------------------ unit level

def _spd(n, seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n) * 0.1


@pytest.mark.parametrize('form', ['joseph', 'ud'])
def test_jump_makes_the_innovation_one_sigma_and_leaves_other_states_alone(form):
    P0 = _spd(6, 1)
    h = np.array([1.0, 0.0, 0.5, 0.0, -1.0, 0.0])
    r, v = 0.5, 40.0
    cov = Covariance(P0, form)
    s2 = widen(cov, h, v, r, Reacquisition('jump', [4, 5]), 100.0)
    P = cov.P
    assert float(h @ P @ h) + r == pytest.approx(v * v, rel=1e-9)       # |beta| = 1 now
    assert s2 == pytest.approx(v * v - float(h @ P0 @ h) - r, rel=1e-9)
    dP = P - P0
    assert np.allclose(dP[:4, :], 0.0, atol=1e-9) and np.allclose(dP[:, :4], 0.0, atol=1e-9)
    assert dP[4, 4] == pytest.approx(s2, rel=1e-9) and abs(dP[5, 5]) < 1e-9   # h does not see state 5
    assert np.all(np.linalg.eigvalsh(P) > 0.0)


def test_scaling_a_subset_is_a_congruence_equal_in_joseph_and_ud():
    P0 = _spd(5, 2)
    h = np.array([1.0, 0.2, 0.0, 0.0, -0.3])
    v, r = 25.0, 1.0
    out = {}
    for form in ('joseph', 'ud'):
        cov = Covariance(P0, form)
        k = widen(cov, h, v, r, Reacquisition('scale', [0, 1, 2]), 10.0)
        out[form] = (k, cov.P)
    (k, Pj), (k2, Pu) = out['joseph'], out['ud']
    assert k == pytest.approx(k2) and k >= 10.0
    np.testing.assert_allclose(Pj, Pu, rtol=1e-9, atol=1e-12)
    sc = np.array([np.sqrt(k)] * 3 + [1.0, 1.0])
    np.testing.assert_allclose(Pj, sc[:, None] * P0 * sc[None, :], rtol=1e-12)
    assert float(h @ Pj @ h) + r >= v * v * (1 - 1e-9)                 # one-sigma at most
    np.testing.assert_allclose(Pj[3:, 3:], P0[3:, 3:], rtol=1e-12)      # the rest untouched


def test_same_sign_run_rule():
    """Outliers of alternating sign (a scattered burst) never re-acquire; a one-signed run does."""
    for same_sign, signs, expect in ((True, [1, -1] * 10, 0), (False, [1, -1] * 10, 3),
                                     (True, [1] * 20, 3)):
        rob = RobustScheme('huber', max_rejections=5, same_sign_run=same_sign)
        x, cov = np.zeros(1), Covariance([[1.0]])
        for sg in signs:
            x[0] = 0.0
            cov.P = [[1.0]]                      # keep the prior fixed: each value is an outlier
            scalar_update(x, cov, [1.0], 30.0 * sg, 1.0, rob)
        assert rob.n_reacquisitions == expect, (same_sign, signs[:2])


def _static_filter(with_vel, gm):
    """A static SINS error filter with position (and velocity) fixes; GPS error states if ``gm``."""
    n = N_STATES + (3 if gm else 0)
    P0 = np.concatenate([[4.0] * 3, [0.01] * 3, [1e-6] * 3, [1e-6] * 3, [1e-12] * 3]
                        + ([[3.0] * 3] if gm else []))
    kf = ErrorStateFilter(P0, robust={'kind': 'huber', 'max_rejections': 5})
    Phi = np.eye(n)
    Phi[POS, VEL] = np.eye(3)
    if gm:
        Phi[gps_slice(N_STATES), gps_slice(N_STATES)] *= np.exp(-1.0 / 60.0)
    Q = np.zeros((n, n))
    Q[VEL, VEL] = np.eye(3) * 1e-6
    if gm:
        Q[gps_slice(N_STATES), gps_slice(N_STATES)] = np.eye(3) * 3.0 * (1 - np.exp(-2.0 / 60.0))
    return kf, Phi, Q


@pytest.mark.parametrize('vel, gm', [('agrees', True), ('agrees', False), (None, True),
                                     ('steps too', True)])
def test_filter_picks_the_rule_from_the_velocity_agreement(vel, gm):
    """A 20 m step of the GPS position for 20 epochs. GPS velocity agreeing, or no GPS velocity at
    all (the SINS, not coasted, cannot jump): a GPS fault, a jump of the GPS error state (or of the
    position without those states), and the velocity estimate is not dragged. GPS velocity stepping
    (1 m/s) at the same time: the SINS may have diverged, navigation states scaled."""
    rng = np.random.default_rng(4)
    kf, Phi, Q = _static_filter(vel is not None, gm)
    lla = np.array([np.radians(55.75), np.radians(37.62), 150.0])
    vel_err, pos_rules = [], []
    for i in range(60):
        kf.predict(Phi, Q)
        kf.x = Phi @ kf.x
        on = 20 <= i < 40
        step = np.array([20.0, 0.0, 0.0]) if on else np.zeros(3)
        rep = kf.update_position(lla, np.eye(3), lla_add_enu(lla, -step + rng.normal(0, 1.0, 3)),
                                 [1.0] * 3)
        if rep.reacquired:
            pos_rules.append(rep.reacquire_rule)
        if vel is not None:
            v_gps = rng.normal(0, 0.05, 3) - (1.0 if on and vel == 'steps too' else 0.0)
            kf.update_velocity(np.zeros(3), np.eye(3), np.zeros(3), v_gps, [0.05] * 3)
            vel_err.append(np.abs(kf.x[VEL]).max())
    c = kf.counts
    if vel == 'steps too':
        # both streams disagree when the step begins: the SINS is suspected first (once the velocity
        # stream has re-acquired the stepped velocity, the two agree again)
        assert pos_rules[0] == 'nav_scaled' and c['reacq_nav_scaled'] >= 2, (pos_rules, c)
        return
    assert c['reacq_gps_fault'] == 2 and c['reacquisitions'] == 2, c
    assert np.abs(kf.x[POS]).max() < 3.0         # the position is back (truth: 0)
    if vel is not None:
        assert max(vel_err) < 0.1                # the step never reaches the velocity (0.05 m/s noise)


# ---------------------------------------------------------------------------------- vehicle level

@pytest.fixture(scope='module')
def veh():
    from limu_damping.core.sim.simulator import simulate_all
    from limu_damping.params.secondary import secondary_config
    from limu_damping.params.simulator import simulator_config
    sim = simulate_all(simulator_config({'scenario': 'vehicle', 'duration_s': 240.0, 'seed': 1,
                                         'vehicle_initial_stationary_s': 70.0,
                                         'gps_outlier_probability': 0.0,
                                         'gps_outage_windows_s': [0.0, 0.0]}))
    lla0 = sim.truth.lla[0]
    base = secondary_config({'initial_lat_deg': float(np.degrees(lla0[0])),
                             'initial_lon_deg': float(np.degrees(lla0[1])),
                             'initial_alt_m': float(lla0[2])})
    clean = _run(sim, base)
    return sim, base, clean


def _run(sim, base, reacquire='targeted', gps_lla=None, keep=None, gyro_bias=None):
    from limu_damping.core.secondary.processor import SecondaryProcessor
    cfg = dataclasses.replace(base, robust=dataclasses.replace(base.robust, reacquire=reacquire))
    g = sim.gps
    lla = g.lla if gps_lla is None else gps_lla
    m = np.ones(g.t_ns.size, bool) if keep is None else keep
    sec = SecondaryProcessor(cfg, record=True)
    sec.add_gps_fix(g.t_ns[m], lla[m], g.sigma_pos_enu[m], g.status[m])
    sec.add_gps_vel(g.t_ns[m], g.vel_n[m], g.sigma_vel[m])
    th = sim.imu.dtheta_b
    if gyro_bias is not None:
        (t0, t1), b = gyro_bias
        th = th.copy()
        w = (sim.imu.t_ns > t0 * S) & (sim.imu.t_ns <= t1 * S)
        th[w] += np.asarray(b) * (sim.imu.t_ns[1] - sim.imu.t_ns[0]) * 1e-9
    sec.add_imu(sim.imu.t_ns, th, sim.imu.dv_b)
    out = sec.outputs()
    idx = np.searchsorted(sim.truth.t_ns, out.t_ns)
    e = position_error_enu(out.lla, sim.truth.lla[idx])
    return sec, out.t_ns * 1e-9, np.hypot(e[:, 0], e[:, 1])


@pytest.mark.slow
def test_gps_step_is_absorbed_by_the_gps_error_states(veh):
    sim, base, (_, tc, hc) = veh
    g = sim.gps
    on = (g.t_ns >= 130 * S) & (g.t_ns < 150 * S)
    lla = g.lla.copy()
    lla[on] = lla_add_enu(lla[on], np.array([20.0, 0.0, 0.0]))
    sec, t, h = _run(sim, base, gps_lla=lla)
    c = sec.kf.counts
    assert c['reacq_gps_fault'] == 2 and c['reacq_nav_scaled'] == 0, c   # step on, step off
    excess = h - np.interp(t, tc, hc)
    # during and after the step the horizontal error stays within 0.5 m of the clean run's (1-2.4 m)
    assert excess[t >= 125.0].max() < 0.5, excess[t >= 125.0].max()
    # scale_all (all of P x100) lets the step into velocity/attitude and overshoots (~60 m)
    _, t_all, h_all = _run(sim, base, reacquire='scale_all', gps_lla=lla)
    assert h_all[t_all >= 150.0].max() > 20.0


@pytest.mark.slow
def test_genuine_ins_error_after_an_outage_is_reacquired(veh):
    """60 s GPS outage with an unmodelled 0.11 deg/s z-gyro bias inside it (the filter's covariance
    does not cover it): ~34 m and 7 deg of heading at the GPS return, both streams disagree."""
    sim, base, (_, tc, hc) = veh
    keep = ~((sim.gps.t_ns >= 130 * S) & (sim.gps.t_ns < 190 * S))
    bias = ((130.0, 190.0), [0.0, 0.0, 2e-3])
    sec, t, h = _run(sim, base, keep=keep, gyro_bias=bias)
    assert h[(t > 185.0) & (t < 190.0)].max() > 25.0                   # a large error to re-acquire
    c = sec.kf.counts
    assert c['reacq_nav_scaled'] >= 1 and c['reacq_gps_fault'] == 0, c
    excess = h - np.interp(t, tc, hc)
    # re-acquired within 2 s of the GPS return (192 s), then within 1.5 m of the clean run to the end
    # (the heading error is observed in the turn at ~220 s and re-acquired from the velocity stream)
    assert excess[t >= 192.0].max() < 1.5, excess[t >= 192.0].max()
    # scale_all leaves ~5 m for 30 s and then jumps to ~70 m in that turn
    _, t_all, h_all = _run(sim, base, reacquire='scale_all', keep=keep, gyro_bias=bias)
    assert (h_all - np.interp(t_all, tc, hc))[t_all >= 192.0].max() > 10.0


@pytest.mark.slow
def test_outliers_are_down_weighted_and_never_reacquired(veh):
    """3 % of the fixes displaced 30 m in a random direction (as the simulator's outliers)."""
    sim, base, (_, tc, hc) = veh
    g = sim.gps
    rng = np.random.default_rng(7)
    idx = np.flatnonzero((g.t_ns > 75 * S) & (rng.random(g.t_ns.size) < 0.03))
    assert idx.size >= 3
    d = rng.normal(size=(idx.size, 3))
    lla = g.lla.copy()
    lla[idx] = lla_add_enu(lla[idx], 30.0 * d / np.linalg.norm(d, axis=1)[:, None])
    sec, t, h = _run(sim, base, gps_lla=lla)
    assert sec.kf.counts['reacquisitions'] == 0
    flagged = {int(ts) for (ts, kind, _, _, fl, _) in sec.innovations() if kind == 'pos' and fl}
    assert {int(k) for k in g.t_ns[idx]} <= flagged
    excess = h - np.interp(t, tc, hc)
    assert np.abs(excess[t >= 75.0]).max() < 0.3, np.abs(excess[t >= 75.0]).max()
