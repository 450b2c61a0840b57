"""Benchmark: batch secondary processing (x real time at 1 kHz, one core) side by side with pyins.

Both navigate the same simulated vehicle drive (IMU 1 kHz, GPS 1 Hz with outliers and an outage),
starting from the same initial state (truth at the end of the rest period with a heading error) and
the same sensor-noise model; both solutions are compared with the truth at 10 Hz.

* ours: :class:`limu_damping.core.secondary.SecondaryProcessor`, alignment from parameters, each
  damping mode; robust (Huber) and plain;
* pyins 1.0 (PyPI ``python-ins``): ``pyins.filters.run_feedback_filter`` (EKF with feedback, plain
  Kalman update, NED/FRD, pandas + numba), and ``pyins.strapdown.Integrator`` alone.

Figures are wall-clock on a shared 2-core machine: noisy (run it twice).

Usage: ``python bench/bench_secondary.py [--duration 900] [--seed 1] [--no-pyins] [--modes]``
"""
from __future__ import annotations

import os

# "one core": small-matrix BLAS calls (15-36 wide) are 10-25x slower with OpenBLAS threads on this
# shared 2-core machine; must be set before numpy is imported
for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from limu_damping.core import earth  # noqa: E402
from limu_damping.core.alignment import euler_from_quat
from limu_damping.core.mechanization import Strapdown
from limu_damping.core.secondary import SecondaryProcessor
from limu_damping.core.simulator import simulate_all
from limu_damping.params.secondary import core_config as secondary_config
from limu_damping.params.simulator import core_config as simulator_config

T_NE = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])   # ENU -> NED
D_BF = np.diag([1.0, -1.0, -1.0])                                          # FLU -> FRD
HEADING_ERR_DEG = 1.0       # initial heading error given to both filters (--heading-error)


OUTAGES = None      # [(start_s, duration_s), ...]; None = one 60 s outage at mid-run


def outages(duration):
    return OUTAGES if OUTAGES is not None else [(0.5 * duration, 60.0)]


def simulate(duration, seed, outliers=True):
    flat = [v for w in outages(duration) for v in w]
    over = {'scenario': 'vehicle', 'duration_s': duration, 'seed': seed,
            'gps_outage_windows_s': flat + [0.0, 0.0] * max(0, 2 - len(flat) // 2)}
    if not outliers:
        over['gps_outlier_probability'] = 0.0
    return simulate_all(simulator_config(over))


def start_index(sim, t_start_s=100.0):
    """Sample whose stamp is t_start (the state there is the initial state; navigation starts after)."""
    return int(np.searchsorted(sim.imu.t_ns, int(t_start_s * 1e9)))


def initial_state(sim, k0):
    tr = sim.truth
    j = int(np.searchsorted(tr.t_ns, sim.imu.t_ns[k0]))
    assert tr.t_ns[j] == sim.imu.t_ns[k0]
    rpy = euler_from_quat(tr.quat_nb[j])
    rpy[2] += np.radians(HEADING_ERR_DEG)      # ENU yaw error = heading error of the same size
    return tr.lla[j], tr.vel_n[j], rpy


def anees(sim, ep, t_from_s):
    """Time-average NEES of the 15 error states at the filter epochs (15 when consistent)."""
    from limu_damping.core.error_model import position_error_enu
    tr = sim.truth
    idx = np.searchsorted(tr.t_ns, ep['t_ns'])
    ok = (idx < tr.t_ns.size) & (ep['t_ns'] * 1e-9 > t_from_s)
    ok[ok] &= tr.t_ns[idx[ok]] == ep['t_ns'][ok]
    i = idx[ok]
    e = np.concatenate([position_error_enu(ep['lla'][ok], tr.lla[i]), ep['vel_n'][ok] - tr.vel_n[i],
                        -(Rotation.from_quat(ep['quat_nb'][ok]) * Rotation.from_quat(tr.quat_nb[i]).inv()
                          ).as_rotvec(),
                        # corrected-minus-true of the navigation states is x - x_hat; of the bias
                        # estimates it is x_hat - x: one sign for the whole vector
                        tr.accel_bias_b[i] - ep['accel_bias_b'][ok], tr.gyro_drift_b[i] - ep['gyro_bias_b'][ok]],
                       axis=1)
    nees = np.einsum('ij,ij->i', e, np.linalg.solve(ep['P'][ok], e[..., None])[..., 0])
    return float(np.mean(nees)), int(ok.sum())


def metrics(sim, t_ns, lla, vel_n, quat_nb, t_from_s):
    tr = sim.truth
    idx = np.searchsorted(tr.t_ns, t_ns)
    ok = idx < tr.t_ns.size
    ok[ok] &= tr.t_ns[idx[ok]] == t_ns[ok]
    t = t_ns[ok] * 1e-9
    idx = idx[ok]
    lla0 = tr.lla[0]
    dpos = earth.lla_to_enu(lla[ok], lla0) - earth.lla_to_enu(tr.lla[idx], lla0)
    dvel = vel_n[ok] - tr.vel_n[idx]
    d_rpy = euler_from_quat(quat_nb[ok]) - euler_from_quat(tr.quat_nb[idx])
    d_rpy = (d_rpy + np.pi) % (2 * np.pi) - np.pi
    dur = t_ns[-1] * 1e-9
    gps = t > t_from_s
    drifts = []
    for o0, length in outages(dur):
        gps &= (t < o0) | (t > o0 + length + 30.0)
        inside = (t >= o0) & (t <= o0 + length)
        drifts.append(float(np.linalg.norm(dpos[inside, :2], axis=1).max()) if inside.any() else np.nan)
    rms = lambda a: float(np.sqrt(np.mean(np.square(a))))   # noqa: E731
    return {'horiz_rms_m': rms(np.linalg.norm(dpos[gps, :2], axis=1)),
            'outage_drifts_m': drifts,
            'vert_rms_m': rms(dpos[gps, 2]),
            'vel_rms_mps': rms(np.linalg.norm(dvel[gps], axis=1)),
            'roll_pitch_rms_deg': float(np.degrees(rms(d_rpy[gps, :2]))),
            'heading_rms_deg': float(np.degrees(rms(d_rpy[gps, 2]))),
            'outage_drift_m': float(np.nanmax(drifts))}


def run_ours(sim, k0, overrides):
    lla, vel, rpy = initial_state(sim, k0)
    cfg = secondary_config({'alignment': 'parameters',
                            'initial_lat_deg': float(np.degrees(lla[0])),
                            'initial_lon_deg': float(np.degrees(lla[1])), 'initial_alt_m': float(lla[2]),
                            'initial_roll_deg': float(np.degrees(rpy[0])),
                            'initial_pitch_deg': float(np.degrees(rpy[1])),
                            'initial_heading_deg': float(90.0 - np.degrees(rpy[2])),
                            'initial_vel_enu_mps': [float(v) for v in vel],
                            'initial_sigma_pos_m': 3.0, 'initial_sigma_vel_mps': 0.1,
                            'initial_sigma_tilt_deg': 0.02, 'initial_sigma_heading_deg': 2.0,
                            **overrides})
    g, imu = sim.gps, sim.imu
    m = g.t_ns > imu.t_ns[k0]
    t0 = time.perf_counter()
    sec = SecondaryProcessor(cfg)
    sec.add_gps_fix(g.t_ns[m], g.lla[m], g.sigma_pos_enu[m], g.status[m])
    sec.add_gps_vel(g.t_ns[m], g.vel_n[m], g.sigma_vel[m])
    sec.add_imu(imu.t_ns[k0 + 1:], imu.dtheta_b[k0 + 1:], imu.dv_b[k0 + 1:])
    sec.flush()
    out = sec.outputs()
    wall = time.perf_counter() - t0
    return wall, out, sec


def run_pyins(sim, k0):
    import pandas as pd
    from pyins import filters, inertial_sensor, measurements, strapdown
    imu, g = sim.imu, sim.gps
    lla, vel, rpy = initial_state(sim, k0)
    t = imu.t_ns[k0:] * 1e-9
    c_enu_flu = Rotation.from_euler('ZYX', rpy[::-1]).as_matrix()
    c_ned_frd = T_NE @ c_enu_flu @ D_BF.T
    rph = Rotation.from_matrix(c_ned_frd).as_euler('xyz', degrees=True)
    pva = pd.Series(np.concatenate([[np.degrees(lla[0]), np.degrees(lla[1]), lla[2]], T_NE @ vel, rph]),
                    index=['lat', 'lon', 'alt', 'VN', 'VE', 'VD', 'roll', 'pitch', 'heading'],
                    name=t[0])
    frd_th = imu.dtheta_b[k0:] @ D_BF.T
    frd_dv = imu.dv_b[k0:] @ D_BF.T
    df = pd.DataFrame(np.hstack([frd_th, frd_dv]), index=t,
                      columns=['gyro_x', 'gyro_y', 'gyro_z', 'accel_x', 'accel_y', 'accel_z'])
    t0 = time.perf_counter()
    inc = strapdown.compute_increments_from_imu(df, 'increment')
    m = g.t_ns > imu.t_ns[k0]
    tg = g.t_ns[m] * 1e-9
    pos = pd.DataFrame(np.column_stack([np.degrees(g.lla[m, 0]), np.degrees(g.lla[m, 1]), g.lla[m, 2]]),
                       index=tg, columns=['lat', 'lon', 'alt'])
    vel_ned = pd.DataFrame(g.vel_n[m] @ T_NE.T, index=tg, columns=['VN', 'VE', 'VD'])
    arw = np.radians(0.003) / 60.0
    gyro = inertial_sensor.EstimationModel(bias_sd=np.radians(0.5) / 3600.0, noise=arw,
                                           bias_walk=np.sqrt(2 * (np.radians(0.01) / 3600) ** 2 / 1800))
    accel = inertial_sensor.EstimationModel(bias_sd=100e-6 * 9.80665, noise=20e-6 * 9.80665,
                                            bias_walk=np.sqrt(2 * (10e-6 * 9.80665) ** 2 / 600))
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        res = filters.run_feedback_filter(pva, 3.0, 0.1, 0.02, 2.0, inc, gyro, accel,
                                          [measurements.Position(pos, 2.5),
                                           measurements.NedVelocity(vel_ned, 0.05)],
                                          time_step=1.0)
    wall_filter = time.perf_counter() - t0
    t1 = time.perf_counter()
    integ = strapdown.Integrator(pva)
    integ.integrate(inc)
    wall_integ = time.perf_counter() - t1
    tr = res.trajectory
    t_ns = np.round(tr.index.values * 1e9).astype(np.int64)
    lla_o = np.column_stack([np.radians(tr['lat']), np.radians(tr['lon']), tr['alt']])
    vel_o = tr[['VE', 'VN', 'VD']].values * [1.0, 1.0, -1.0]
    c = Rotation.from_euler('xyz', tr[['roll', 'pitch', 'heading']].values, degrees=True).as_matrix()
    q = Rotation.from_matrix(T_NE.T @ c @ D_BF).as_quat()
    return wall_filter, wall_integ, (t_ns, lla_o, vel_o, q)


def our_strapdown_time(sim, k0, k=10):
    lla, vel, rpy = initial_state(sim, k0)
    from limu_damping.core.alignment import attitude_from_euler
    sd = Strapdown(lla, vel, attitude_from_euler(*rpy), k)
    t0 = time.perf_counter()
    sd.run(sim.imu.dtheta_b[k0 + 1:], sim.imu.dv_b[k0 + 1:], 1e-3)
    return time.perf_counter() - t0


def fmt(m):
    return (f"{m['horiz_rms_m']:6.2f} {m['vert_rms_m']:6.2f} {m['vel_rms_mps']:7.3f} "
            f"{m['roll_pitch_rms_deg']:8.4f} {m['heading_rms_deg']:8.3f} {m['outage_drift_m']:7.2f}")


def table(seeds, duration):
    """Seeds x damping modes x {robust, plain}, contaminated and clean GPS: pooled figures."""
    configs = [(f'{mode} {kind}', {'damping_mode': mode, 'robust_kind': 'huber' if kind == 'robust'
                                   else 'none'})
               for mode in ('open_loop', 'full', 'partial', 'adaptive') for kind in ('robust', 'plain')]
    res = {}
    for seed in seeds:
        for clean in (False, True):
            sim = simulate(duration, seed, outliers=not clean)
            k0 = start_index(sim)
            t_from = k0 * 1e-3 + 60.0
            for name, over in configs:
                if clean and not name.startswith('full'):
                    continue
                _, out, sec = run_ours(sim, k0, over)
                m = metrics(sim, out.t_ns, out.lla, out.vel_n, out.quat_nb, t_from)
                m['anees'] = anees(sim, sec.epoch_solutions(), t_from)[0]
                res.setdefault((name, clean), []).append(m)
            print(f'  seed {seed} clean={clean} done', flush=True)
    print(f'\n{len(seeds)} seeds x {duration:.0f} s, outages {outages(duration)}; '
          'RMS over seeds of the per-run figures (ANEES: mean; 15 = consistent)')
    print(f"{'config':22s} {'GPS':6s} {'horizRMS':>8s} {'vertRMS':>8s} {'velRMS':>7s} {'head deg':>8s} "
          + ' '.join(f'drift{int(w[1])}s' for w in outages(duration)) + '   ANEES')
    for (name, clean), ms in res.items():
        r = lambda k: float(np.sqrt(np.mean([m[k] ** 2 for m in ms])))   # noqa: E731
        drifts = np.sqrt(np.nanmean(np.square([m['outage_drifts_m'] for m in ms]), axis=0))
        print(f"{name:22s} {'clean' if clean else 'dirty':6s} {r('horiz_rms_m'):8.2f} {r('vert_rms_m'):8.2f} "
              f"{r('vel_rms_mps'):7.3f} {r('heading_rms_deg'):8.3f} "
              + ' '.join(f'{d:9.2f}' for d in drifts) + f"  {np.mean([m['anees'] for m in ms]):7.1f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=900.0)
    ap.add_argument('--seed', type=int, default=1)
    ap.add_argument('--no-pyins', action='store_true')
    ap.add_argument('--modes', action='store_true', help='also every damping mode x {robust, plain}')
    ap.add_argument('--clean', action='store_true', help='GPS without outliers')
    ap.add_argument('--heading-error', type=float, default=HEADING_ERR_DEG,
                    help='initial heading error of both filters, deg (model-mismatch case: 20)')
    ap.add_argument('--table', default='', help='comma-separated seeds: the modes x robust/plain table')
    ap.add_argument('--outages', default='', help='flat start_s,duration_s list (default: 60 s mid-run)')
    a = ap.parse_args()
    globals()['HEADING_ERR_DEG'] = a.heading_error
    if a.outages:
        flat = [float(v) for v in a.outages.split(',')]
        globals()['OUTAGES'] = [(flat[i], flat[i + 1]) for i in range(0, len(flat), 2)]
    if a.table:
        table([int(v) for v in a.table.split(',')], a.duration)
        return
    print(f'simulating vehicle {a.duration:.0f} s, seed {a.seed}, outliers {not a.clean}, '
          f'initial heading error {a.heading_error} deg ...')
    sim = simulate(a.duration, a.seed, outliers=not a.clean)
    k0 = start_index(sim)
    nav_s = (sim.imu.t_ns[-1] - sim.imu.t_ns[k0]) * 1e-9
    t_from = k0 * 1e-3 + 60.0
    head = ('run', 'wall_s', 'x_rt', 'horizRMS', 'vertRMS', 'velRMS', 'rollpitch', 'heading',
            'outage')
    print(f"{head[0]:34s} {head[1]:>7s} {head[2]:>7s}   horiz   vert  vel m/s  tilt deg  head deg"
          "  outage m")
    runs = [('ours full robust(huber)', {})]
    if a.modes:
        for mode in ('open_loop', 'full', 'partial', 'adaptive'):
            for kind in ('huber', 'none'):
                if (mode, kind) != ('full', 'huber'):
                    runs.append((f'ours {mode} {"robust" if kind == "huber" else "plain"}',
                                 {'damping_mode': mode, 'robust_kind': kind}))
    walls = []
    for name, over in runs:
        wall, out, sec = run_ours(sim, k0, over)
        walls.append(wall)
        m = metrics(sim, out.t_ns, out.lla, out.vel_n, out.quat_nb, t_from)
        a_nees, n_ep = anees(sim, sec.epoch_solutions(), t_from)
        print(f'{name:34s} {wall:7.2f} {nav_s / wall:7.1f}   {fmt(m)}  ANEES {a_nees:6.1f}'
              f' ({n_ep} epochs) GPS outliers {sec.kf.counts["pos_outliers"]}')
    sd_wall = our_strapdown_time(sim, k0)
    print(f"{'ours strapdown only (K=10)':34s} {sd_wall:7.2f} {nav_s / sd_wall:7.1f}")
    if not a.no_pyins:
        wall_f, wall_i, (t_ns, lla_o, vel_o, q) = run_pyins(sim, k0)
        m = metrics(sim, t_ns, lla_o, vel_o, q, t_from)
        print(f"{'pyins run_feedback_filter (plain)':34s} {wall_f:7.2f} {nav_s / wall_f:7.1f}   {fmt(m)}")
        print(f"{'pyins Integrator only':34s} {wall_i:7.2f} {nav_s / wall_i:7.1f}")
        print(f'wall-time ratio pyins filter / ours (full, robust): {wall_f / walls[0]:.1f}; '
              f'pyins Integrator / our strapdown: {wall_i / sd_wall:.1f}')
    print(f'(navigated {nav_s:.0f} s of 1 kHz IMU; x_rt = simulated seconds per wall second; '
          'shared 2-core machine: noisy)')


if __name__ == '__main__':
    main()
