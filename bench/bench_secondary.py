"""Benchmark: batch secondary processing (x real time at 1 kHz, one core) side by side with pyins.

Both navigate the same simulated vehicle drive (IMU 1 kHz, GPS 1 Hz with outliers and an outage),
starting from the same initial state (truth at the end of the rest period with a heading error) and
the same sensor-noise model; both solutions are compared with the truth at 10 Hz.

* ours: :class:`limu_damping.core.secondary.processor.SecondaryProcessor`, alignment from parameters, each
  damping mode; robust (Huber) and plain;
* pyins 1.0 (PyPI ``python-ins``): ``pyins.filters.run_feedback_filter`` (EKF with feedback, plain
  Kalman update, NED/FRD, pandas + numba), and ``pyins.strapdown.Integrator`` alone.

Figures are wall-clock on a shared 2-core machine: noisy (run it twice).

Usage: ``python bench/bench_secondary.py [--duration 900] [--seed 1] [--no-pyins] [--modes]
[--states 15|21]``

The modes x filters table (``--table 1,2,3,4,5 --duration 3600 --outages 600,60,1800,300 --json out.json``):
per seed, one vehicle simulation with 3 % GPS outliers of 30 m and one without (both with the two
outages), each navigated by the four damping modes x {robust (Huber), plain KF}; the clean one also by
the 15-state filter (ANEES 15 vs 21 states), the contaminated one also by the four modes with a
20 deg initial heading error (model mismatch: the error model is linear in psi). Prints Markdown
tables (pooled over seeds) and writes every per-run figure to JSON. CPU-heavy: ~25 runs of 1 h per
seed; run it once, in the background, with ``nice``.
"""
from __future__ import annotations

import os

# "one core": small-matrix BLAS calls (15-36 wide) are 10-25x slower with OpenBLAS threads on this
# shared 2-core machine; must be set before numpy is imported
for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402
from scipy.stats import chi2  # noqa: E402

from limu_damping.core.common import earth  # noqa: E402
from limu_damping.core.secondary.alignment import euler_from_quat  # noqa: E402
from limu_damping.core.secondary.mechanization import Strapdown  # noqa: E402
from limu_damping.core.secondary.processor import SecondaryProcessor  # noqa: E402
from limu_damping.core.sim.imu_model import misalignment_matrix  # noqa: E402
from limu_damping.core.sim.simulator import simulate_all  # noqa: E402
from limu_damping.params.secondary import secondary_config  # noqa: E402
from limu_damping.params.simulator import simulator_config  # noqa: E402

T_NE = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])   # ENU -> NED
D_BF = np.diag([1.0, -1.0, -1.0])                                          # FLU -> FRD
HEADING_ERR_DEG = 1.0       # initial heading error given to both filters (--heading-error)


OUTAGES = None      # [(start_s, duration_s), ...]; None = one 60 s outage at mid-run


def outages(duration):
    return OUTAGES if OUTAGES is not None else [(0.5 * duration, 60.0)]


def simulate(duration, seed, outliers=True):
    """The vehicle run; the simulator's SI config is kept as ``sim.cfg`` (for the ANEES truth)."""
    flat = [v for w in outages(duration) for v in w]
    over = {'scenario': 'vehicle', 'duration_s': duration, 'seed': seed,
            'gps_outage_windows_s': flat + [0.0, 0.0] * max(0, 2 - len(flat) // 2)}
    if not outliers:
        over['gps_outlier_probability'] = 0.0
    cfg = simulator_config(over)
    sim = simulate_all(cfg)
    sim.cfg = cfg
    return sim


def start_index(sim, t_start_s=100.0):
    """Sample whose stamp is t_start (the state there is the initial state; navigation starts after)."""
    return int(np.searchsorted(sim.imu.t_ns, int(t_start_s * 1e9)))


def initial_state(sim, k0, heading_err_deg=None):
    tr = sim.truth
    j = int(np.searchsorted(tr.t_ns, sim.imu.t_ns[k0]))
    assert tr.t_ns[j] == sim.imu.t_ns[k0]
    rpy = euler_from_quat(tr.quat_nb[j])
    # ENU yaw error = heading error of the same size
    rpy[2] += np.radians(HEADING_ERR_DEG if heading_err_deg is None else heading_err_deg)
    return tr.lla[j], tr.vel_n[j], rpy


def anees(sim, ep, t_from_s, effective=False, scale_factor_states=True):
    """Time-average NEES of the 15 error states at the filter epochs (15 when consistent).

    ``effective``: the accelerometer-bias truth includes the quasi-constant part of the simulated
    errors the filter has no states for (as ``limu-damping evaluate`` does): ``(M_a - I) f_b`` with
    15 states, its misalignment part alone with 21 (f_b: the measured specific force averaged over
    the epoch). Needs ``sim.cfg`` (:func:`simulate`)."""
    from limu_damping.core.secondary.error_model import position_error_enu
    tr = sim.truth
    idx = np.searchsorted(tr.t_ns, ep['t_ns'])
    ok = (idx < tr.t_ns.size) & (ep['t_ns'] * 1e-9 > t_from_s)
    ok[ok] &= tr.t_ns[idx[ok]] == ep['t_ns'][ok]
    i = idx[ok]
    ba_true = tr.accel_bias_b[i]
    if effective:
        c = sim.cfg
        sf = np.zeros(3) if scale_factor_states else np.asarray(c.accel.scale_factor, float)
        dM = misalignment_matrix(sf, c.accel.misalignment_rad) - np.eye(3)
        t, et = sim.imu.t_ns, ep['t_ns']
        edges = np.searchsorted(t, np.concatenate([[2 * et[0] - et[1]], et]), side='right')
        cdv = np.vstack([np.zeros((1, 3)), np.cumsum(sim.imu.dv_b, axis=0)])
        tt = np.concatenate([[t[0] - 1_000_000], t])          # tt[k] = end of sample k - 1
        span = np.maximum((tt[edges[1:]] - tt[edges[:-1]]) * 1e-9, 1e-9)
        f_b = (cdv[edges[1:]] - cdv[edges[:-1]]) / span[:, None]
        ba_true = ba_true + (f_b @ dM.T)[ok]
    e = np.concatenate([position_error_enu(ep['lla'][ok], tr.lla[i]), ep['vel_n'][ok] - tr.vel_n[i],
                        -(Rotation.from_quat(ep['quat_nb'][ok]) * Rotation.from_quat(tr.quat_nb[i]).inv()
                          ).as_rotvec(),
                        # corrected-minus-true of the navigation states is x - x_hat; of the bias
                        # estimates it is x_hat - x: one sign for the whole vector
                        ba_true - ep['accel_bias_b'][ok], tr.gyro_drift_b[i] - ep['gyro_bias_b'][ok]],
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
    hor = np.linalg.norm(dpos[:, :2], axis=1)
    early = (t > t_from_s - 60.0) & (t <= t_from_s + 240.0)     # first 300 s of navigation
    return {'horiz_rms_m': rms(hor[gps]),
            'early_horiz_rms_m': rms(hor[early]) if early.any() else float('nan'),
            'max_horiz_m': float(hor.max()),
            'outage_drifts_m': drifts,
            'vert_rms_m': rms(dpos[gps, 2]),
            'vel_rms_mps': rms(np.linalg.norm(dvel[gps], axis=1)),
            'roll_pitch_rms_deg': float(np.degrees(rms(d_rpy[gps, :2]))),
            'heading_rms_deg': float(np.degrees(rms(d_rpy[gps, 2]))),
            'outage_drift_m': float(np.nanmax(drifts))}


def run_ours(sim, k0, overrides, heading_err_deg=None):
    lla, vel, rpy = initial_state(sim, k0, heading_err_deg)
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
    sec = SecondaryProcessor(cfg, record=True)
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
    from limu_damping.core.secondary.alignment import attitude_from_euler
    sd = Strapdown(lla, vel, attitude_from_euler(*rpy), k)
    t0 = time.perf_counter()
    sd.run(sim.imu.dtheta_b[k0 + 1:], sim.imu.dv_b[k0 + 1:], 1e-3)
    return time.perf_counter() - t0


def fmt(m):
    return (f"{m['horiz_rms_m']:6.2f} {m['vert_rms_m']:6.2f} {m['vel_rms_mps']:7.3f} "
            f"{m['roll_pitch_rms_deg']:8.4f} {m['heading_rms_deg']:8.3f} {m['outage_drift_m']:7.2f}")


MODES = ('open_loop', 'full', 'partial', 'adaptive')
KINDS = {'robust': 'huber', 'plain': 'none'}
GROUP_NAMES = ('pos', 'vel', 'att', 'accel_bias', 'gyro_bias', 'accel_scale', 'gyro_scale')
MISMATCH_HEADING_DEG = 20.0


def lambda_summary(sec):
    """Adaptive Lambda per state group: final (mean over the 3 axes), min and max over the run, and
    the number of epochs in which each state was adapted (mean over the axes)."""
    _, lam = sec.lambda_trace()
    if lam.size == 0:
        return {}
    out = {}
    for g in range(lam.shape[1] // 3):
        sl = slice(3 * g, 3 * g + 3)
        out[GROUP_NAMES[g]] = {'final': float(lam[-1, sl].mean()), 'min': float(lam[:, sl].min()),
                               'max': float(lam[:, sl].max()),
                               'adapted_epochs': float(sec.damping.n_adapted[sl].mean())}
    return out


def run_one(sim, k0, case, mode, kind, states, heading_err_deg, t_from):
    over = {'damping_mode': mode, 'robust_kind': KINDS[kind], 'scale_factor_states': states == 21}
    wall, out, sec = run_ours(sim, k0, over, heading_err_deg)
    m = metrics(sim, out.t_ns, out.lla, out.vel_n, out.quat_nb, t_from)
    ep = sec.epoch_solutions()
    m['anees_plain'], m['anees_epochs'] = anees(sim, ep, t_from)
    m['anees_effective'] = anees(sim, ep, t_from, effective=True, scale_factor_states=states == 21)[0]
    m.update(case=case, mode=mode, kind=kind, states=states, heading_err_deg=heading_err_deg,
             wall_s=wall, x_rt=(sim.imu.t_ns[-1] - sim.imu.t_ns[k0]) * 1e-9 / wall,
             gps_pos_flagged=int(sec.kf.counts['pos_outliers']),
             reacquisitions=int(sec.kf.counts['reacquisitions']))
    if mode == 'adaptive':
        m['lambda'] = lambda_summary(sec)
    return m


def anees_band(n_epochs, dim=15):
    """95 % band of the mean of ``n_epochs`` independent chi-square(dim) values (the epochs are
    correlated in time, so the true band is wider)."""
    return tuple(float(v) for v in chi2.ppf([0.025, 0.975], dim * n_epochs) / n_epochs)


def table(seeds, duration, json_path=None, extra_seeds=None, only=None):
    """The modes x filters table (module docstring): runs, prints Markdown, writes JSON (after every run, so
    that an interrupted run keeps what it did). ``extra_seeds``: the seeds that also get the 15-state
    and the heading-mismatch runs (default: all). ``only``: run just these ``(case, mode, kind,
    states)`` of the plan (e.g. the rest of an interrupted table)."""
    rows = []
    t_start = time.perf_counter()
    extra = set(seeds if extra_seeds is None else extra_seeds)

    def dump():
        if json_path:
            with open(json_path, 'w') as f:
                json.dump({'seeds': list(seeds), 'duration_s': duration, 'outages': outages(duration),
                           'heading_err_deg': HEADING_ERR_DEG,
                           'mismatch_heading_deg': MISMATCH_HEADING_DEG, 'runs': rows}, f, indent=1)
    for seed in seeds:
        for case in ('dirty', 'clean'):
            if only is not None and not any(o[0] == case or (o[0] == 'mismatch' and case == 'dirty')
                                            for o in only):
                continue
            sim = simulate(duration, seed, outliers=case == 'dirty')
            k0 = start_index(sim)
            t_from = k0 * 1e-3 + 60.0
            plan = [(case, mode, kind, 21, HEADING_ERR_DEG) for mode in MODES for kind in KINDS]
            if seed in extra and case == 'clean':
                plan.append((case, 'full', 'robust', 15, HEADING_ERR_DEG))
            elif seed in extra:
                plan += [('mismatch', mode, 'robust', 21, MISMATCH_HEADING_DEG) for mode in MODES]
            if only is not None:
                plan = [(c, m_, k_, st, HEADING_ERR_DEG if c != 'mismatch' else MISMATCH_HEADING_DEG)
                        for c, m_, k_, st in only if c == case or (c == 'mismatch' and case == 'dirty')]
            for c, mode, kind, states, head in plan:
                m = run_one(sim, k0, c, mode, kind, states, head, t_from)
                m['seed'] = seed
                rows.append(m)
                dump()
                print(f"  seed {seed} {c:8s} {mode:9s} {kind:6s} {states} states: horiz "
                      f"{m['horiz_rms_m']:.2f} m, drifts {np.round(m['outage_drifts_m'], 1).tolist()} m, "
                      f"ANEES {m['anees_effective']:.1f} (plain truth {m['anees_plain']:.1f}), "
                      f"{m['x_rt']:.0f}x rt, {time.perf_counter() - t_start:.0f} s", flush=True)
            del sim
    dump()
    print_tables(rows, seeds, duration)


def tables_from_json(paths, only_seeds=None):
    """Print the tables of one or more ``--json`` files (e.g. seeds run in parallel processes),
    optionally of ``only_seeds``."""
    rows, seeds, duration = [], [], None
    for p in paths:
        with open(p) as f:
            doc = json.load(f)
        rows += doc['runs']
        seeds += sorted({r['seed'] for r in doc['runs']})
        duration = doc['duration_s']
        globals()['OUTAGES'] = [tuple(w) for w in doc['outages']]
    if only_seeds:
        rows = [r for r in rows if r['seed'] in only_seeds]
        seeds = [s for s in seeds if s in only_seeds]
    print_tables(rows, sorted(set(seeds)), duration)


def _pool(rows, key):
    """RMS over the runs of a per-run figure (NaN-safe)."""
    v = np.array([r[key] for r in rows], float)
    return float(np.sqrt(np.nanmean(v ** 2, axis=0))) if v.ndim == 1 else np.sqrt(np.nanmean(v ** 2, axis=0))


def print_tables(rows, seeds, duration):
    def sel(case, mode, kind, states=21):
        return [r for r in rows if (r['case'], r['mode'], r['kind'], r['states'])
                == (case, mode, kind, states)]
    outs = outages(duration)
    dnames = [f'{int(w[1])} s outage drift' for w in outs]
    print(f'\n### Vehicle {duration / 3600:.1f} h, GPS 1 Hz, seeds {",".join(map(str, seeds))}, outages '
          + ', '.join(f'{int(d)} s at {int(a)} s' for a, d in outs) + '\n')
    print('RMS over the seeds of each run\'s figure; "GPS" = 3 % outliers of 30 m; "clean" = none; '
          'position RMS while GPS is available (outages + 30 s excluded); drifts: largest horizontal '
          'error inside each outage (GPS data); ANEES (15 = consistent): clean data, mean over seeds, '
          'accelerometer-bias truth incl. the misalignment x f_b part (plain-bias truth in brackets).\n')
    print('| mode | filter | horiz RMS (GPS) | horiz RMS (clean) | GPS / clean | vert RMS (GPS) | '
          'vert RMS (clean) | ' + ' | '.join(dnames) + ' | ANEES clean | seeds (GPS) |')
    print('|' + '---|' * (8 + len(dnames)))
    for mode in MODES:
        for kind in KINDS:
            d, c = sel('dirty', mode, kind), sel('clean', mode, kind)
            if not d:
                continue
            # clean figures over the seeds that have both runs (an interrupted table may lack some)
            sd = {r['seed'] for r in c}
            dc = [r for r in d if r['seed'] in sd]
            hd, vd = _pool(d, 'horiz_rms_m'), _pool(d, 'vert_rms_m')
            drifts = _pool(d, 'outage_drifts_m')
            seeds_d = ','.join(str(r['seed']) for r in d)
            if c and dc:
                hc = _pool(c, 'horiz_rms_m')
                an = np.mean([r['anees_effective'] for r in c])
                anp = np.mean([r['anees_plain'] for r in c])
                clean = (f"{hc:.2f} m | {_pool(dc, 'horiz_rms_m') / hc:.3f} | {vd:.2f} m | "
                         f"{_pool(c, 'vert_rms_m'):.2f} m")
                an_s = f'{an:.1f} ({anp:.1f})'
            else:
                clean, an_s = f'— | — | {vd:.2f} m | —', '—'
            print(f'| {mode} | {kind} | {hd:.2f} m | {clean} | '
                  + ' | '.join(f'{x:.1f} m' for x in np.atleast_1d(drifts)) + f' | {an_s} | {seeds_d} |')
    c = sel('clean', 'full', 'robust')
    if c:
        n = sum(r['anees_epochs'] for r in c)
        lo, hi = anees_band(n)
        lo1, hi1 = anees_band(int(np.mean([r['anees_epochs'] for r in c])))
        print(f'\nANEES 95 % band: pooled over the {len(c)} clean runs ({n} epochs) [{lo:.2f}, {hi:.2f}]; '
              f'one run [{lo1:.2f}, {hi1:.2f}] (independent epochs; correlated epochs widen it).')
        per = ', '.join(f"{r['anees_effective']:.1f}" for r in c)
        print(f'Full robust, 21 states, per seed: {per}.')
    c15 = sel('clean', 'full', 'robust', 15)
    c = [r for r in c if r['seed'] in {q['seed'] for q in c15}]      # the same seeds
    if c15 and c:
        w21 = np.mean([r['wall_s'] for r in c])
        w15 = np.mean([r['wall_s'] for r in c15])
        print(f"15 states (clean, full robust): ANEES {np.mean([r['anees_effective'] for r in c15]):.1f} "
              f"(plain truth {np.mean([r['anees_plain'] for r in c15]):.1f}), horiz RMS "
              f"{_pool(c15, 'horiz_rms_m'):.2f} m; 21 states: ANEES "
              f"{np.mean([r['anees_effective'] for r in c]):.1f} "
              f"(plain {np.mean([r['anees_plain'] for r in c]):.1f}), "
              f"horiz {_pool(c, 'horiz_rms_m'):.2f} m (seeds {','.join(str(r['seed']) for r in c)}); "
              f"wall per 1 h run 21 / 15 states: {w21 / w15:.2f}")
    print(f'\n### Model mismatch: {MISMATCH_HEADING_DEG:.0f} deg initial heading error (GPS with outliers, '
          'robust)\n')
    print('| mode | horiz RMS first 300 s | max horiz error | horiz RMS (GPS) | heading RMS | '
          + ' | '.join(dnames) + ' |')
    print('|' + '---|' * (5 + len(dnames)))
    for mode in MODES:
        mm = sel('mismatch', mode, 'robust')
        if mm:
            drifts = _pool(mm, 'outage_drifts_m')
            print(f"| {mode} | {_pool(mm, 'early_horiz_rms_m'):.2f} m | "
                  f"{max(r['max_horiz_m'] for r in mm):.1f} m | {_pool(mm, 'horiz_rms_m'):.2f} m | "
                  f"{_pool(mm, 'heading_rms_deg'):.3f} deg | "
                  + ' | '.join(f'{x:.1f} m' for x in np.atleast_1d(drifts)) + ' |')
    print('\n### Adaptive Lambda (per group: final value, mean over axes and seeds; [min, max] over the '
          'run; epochs adapted)\n')
    print('| case | ' + ' | '.join(GROUP_NAMES) + ' |')
    print('|' + '---|' * (1 + len(GROUP_NAMES)))
    for case, kind in (('dirty', 'robust'), ('clean', 'robust'), ('mismatch', 'robust')):
        ad = [r for r in sel(case, 'adaptive', kind) if r.get('lambda')]
        if not ad:
            continue
        cells = []
        for g in GROUP_NAMES:
            v = [r['lambda'][g] for r in ad if g in r['lambda']]
            if v:
                cells.append(f"{np.mean([x['final'] for x in v]):.2f} [{min(x['min'] for x in v):.2f}, "
                             f"{max(x['max'] for x in v):.2f}] "
                             f"{np.mean([x['adapted_epochs'] for x in v]):.0f}")
        print(f'| {case} {kind} | ' + ' | '.join(cells) + ' |')
    print('\nx real time of the runs (wall, loaded machine): median '
          f"{np.median([r['x_rt'] for r in rows]):.0f}x")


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
    ap.add_argument('--json', default='', help='--table: write every per-run figure here')
    ap.add_argument('--extra-seeds', default=None,
                    help='--table: seeds that also get the 15-state and mismatch runs (default all)')
    ap.add_argument('--tables-from', default='', help='comma-separated --json files: print their tables '
                    '(of the --table seeds if given)')
    ap.add_argument('--only', default='', help='--table: comma-separated case:mode:kind:states '
                    '(case dirty|clean|mismatch) to run instead of the whole plan')
    ap.add_argument('--states', type=int, choices=(15, 21), default=21,
                    help='error states of our filter (21: with scale factors)')
    ap.add_argument('--outages', default='', help='flat start_s,duration_s list (default: 60 s mid-run)')
    a = ap.parse_args()
    globals()['HEADING_ERR_DEG'] = a.heading_error
    if a.outages:
        flat = [float(v) for v in a.outages.split(',')]
        globals()['OUTAGES'] = [(flat[i], flat[i + 1]) for i in range(0, len(flat), 2)]
    if a.tables_from:
        tables_from_json(a.tables_from.split(','), [int(v) for v in a.table.split(',')] if a.table else None)
        return
    if a.table:
        extra = None if a.extra_seeds is None else [int(v) for v in a.extra_seeds.split(',') if v]
        only = None
        if a.only:
            only = [(c, m, k, int(st)) for c, m, k, st in (e.split(':') for e in a.only.split(','))]
        table([int(v) for v in a.table.split(',')], a.duration, a.json or None, extra, only)
        return
    print(f'simulating vehicle {a.duration:.0f} s, seed {a.seed}, outliers {not a.clean}, '
          f'initial heading error {a.heading_error} deg ...')
    sim = simulate(a.duration, a.seed, outliers=not a.clean)
    k0 = start_index(sim)
    nav_s = (sim.imu.t_ns[-1] - sim.imu.t_ns[k0]) * 1e-9
    t_from = k0 * 1e-3 + 60.0
    head = ('run', 'wall_s', 'x_rt', 'horizRMS', 'vertRMS', 'velRMS', 'rollpitch', 'heading',
            'outage')
    print(f'{head[0]:34s} {head[1]:>7s} {head[2]:>7s}   horiz   vert  vel m/s  tilt deg  head deg'
          '  outage m')
    base = {'scale_factor_states': a.states == 21}
    runs = [(f'ours full robust(huber) {a.states} st', base)]
    if a.modes:
        for mode in ('open_loop', 'full', 'partial', 'adaptive'):
            for kind in ('huber', 'none'):
                if (mode, kind) != ('full', 'huber'):
                    runs.append((f'ours {mode} {"robust" if kind == "huber" else "plain"}',
                                 {**base, 'damping_mode': mode, 'robust_kind': kind}))
    walls = []
    for name, over in runs:
        wall, out, sec = run_ours(sim, k0, over)
        walls.append(wall)
        m = metrics(sim, out.t_ns, out.lla, out.vel_n, out.quat_nb, t_from)
        ep = sec.epoch_solutions()
        a_nees, n_ep = anees(sim, ep, t_from)
        a_eff = anees(sim, ep, t_from, effective=True, scale_factor_states=a.states == 21)[0]
        print(f'{name:34s} {wall:7.2f} {nav_s / wall:7.1f}   {fmt(m)}  ANEES {a_nees:6.1f}'
              f' (misalignment-aware truth {a_eff:.1f}; {n_ep} epochs) GPS outliers '
              f'{sec.kf.counts["pos_outliers"]}')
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
