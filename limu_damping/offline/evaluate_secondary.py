"""Evaluation of the secondary level: navigation errors against a reference, NEES, plots.

Reads what :func:`limu_damping.offline.process.process_bag` wrote: /limu/nav/odometry (ENU about the
first solution, origin in the processing metadata), the per-epoch corrected state + 15-state
covariance (:data:`~limu_damping.offline.process.SECONDARY_EPOCH_TOPIC`), the Lambda trace and the
GPS innovations. The reference (:mod:`limu_damping.offline.reference`) is the simulator's truth
(/limu/truth/odometry) by default, or a topic or file the user names; it is interpolated at the
navigation output stamps (:class:`~limu_damping.offline.reference.ReferenceTrack`). The sensor
states' truth exists only in a simulated bag (/limu/truth/drift, /limu/truth/accel_bias, and
/limu/drift for what the primary already compensated).

Metrics (``secondary.*``): horizontal / vertical position RMS and velocity RMS over the time GPS is
available (outside outages; the outputs start after the alignment), attitude RMS (roll, pitch,
heading), the largest horizontal error inside a GPS outage (a gap in /gps/fix longer than
:data:`OUTAGE_PERIODS` GPS periods), the ANEES of the 9 navigation states against the reference and
the ANEES of all 15 (time average of the NEES; 15 when consistent, not divided by the dimension).
Truth of the sensor states: the gyro drift left in the stream the secondary saw (true drift minus
the compensation the primary applied, :func:`primary_compensation`, held between its epochs) and
the accelerometer bias plus the quasi-constant part of the errors the filter has no states for:
``(M_a - I) f_b`` with the 15-state model, its misalignment (off-diagonal) part alone with the
21-state model, whose scale-factor states carry the diagonal (with the plain bias truth the ANEES
is reported as ``secondary.anees_plain_bias_truth``). Per-block ANEES (3 each when consistent) show
where an inconsistency sits. A metric whose input is missing is left out and named, with the reason, in the
``na`` dict the caller passes (docs/evaluation.md lists them).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from limu_damping.core.common import earth
from limu_damping.core.secondary.error_model import position_error_enu
from limu_damping.io.bag import BagReader
from limu_damping.io.text.series import ReferenceSeries
from limu_damping.offline import plots
from limu_damping.offline.process import (
    PRIMARY_COMPENSATION_TOPIC,
    PROCESSING_KEY,
    SECONDARY_EPOCH_TOPIC,
    SECONDARY_INNOVATION_TOPIC,
    SECONDARY_LAMBDA_TOPIC,
    SIMULATOR_KEY,
    read_custom_json,
    read_float64_records,
)
from limu_damping.offline.reference import ReferenceError, ReferenceTrack, simulator_truth_reference

__all__ = ['evaluate_secondary', 'gps_outages', 'attitude_errors_rph', 'nees']

OUTAGE_PERIODS = 3.0
N_STATES = 15
LAMBDA_LABELS = ('dr E', 'dr N', 'dr U', 'dv E', 'dv N', 'dv U', 'psi E', 'psi N', 'psi U',
                 'ba x', 'ba y', 'ba z', 'bg x', 'bg y', 'bg z',
                 'sa x', 'sa y', 'sa z', 'sg x', 'sg y', 'sg z')     # the last 6: 21-state model


def gps_outages(t_fix_ns: np.ndarray, periods: float = OUTAGE_PERIODS) -> list[tuple[int, int]]:
    """``(start_ns, end_ns)`` of every gap between consecutive fixes longer than ``periods`` times the
    median fix interval (start = last fix before the gap, end = first fix after it)."""
    t = np.sort(np.asarray(t_fix_ns, np.int64))
    if t.size < 3:
        return []
    d = np.diff(t)
    period = float(np.median(d))
    idx = np.flatnonzero(d > periods * period)
    return [(int(t[i]), int(t[i + 1])) for i in idx]


def in_windows(t_ns: np.ndarray, windows) -> np.ndarray:
    """Boolean mask of ``t_ns`` inside any ``(start, end]`` window."""
    mask = np.zeros(np.shape(t_ns), bool)
    for a, b in windows:
        mask |= (t_ns > a) & (t_ns <= b)
    return mask


def attitude_errors_rph(quat_est, quat_true) -> np.ndarray:
    """Roll, pitch, heading errors (rad, estimated minus true, wrapped to +-pi), ``(n, 3)``.

    Euler angles of ``C_nb`` (ENU/FLU) as scipy 'ZYX' (yaw about Up from East, pitch, roll); heading
    (clockwise from North) is minus the yaw.
    """
    e = Rotation.from_quat(quat_est).as_euler('ZYX')
    t = Rotation.from_quat(quat_true).as_euler('ZYX')
    d = np.angle(np.exp(1j * (e - t)))
    return np.stack([d[:, 2], d[:, 1], -d[:, 0]], axis=1)


def psi_error(quat_est, quat_true) -> np.ndarray:
    """``psi`` (rad, ENU) with ``C_est = exp(-[psi x]) C_true`` (the filter's attitude error)."""
    return -(Rotation.from_quat(quat_est) * Rotation.from_quat(quat_true).inv()).as_rotvec()


def nees(err: np.ndarray, P: np.ndarray) -> np.ndarray:
    """``e^T P^-1 e`` per row (``err`` (m, k), ``P`` (m, k, k)); NaN where P is singular."""
    out = np.full(err.shape[0], np.nan)
    for i in range(err.shape[0]):
        try:
            out[i] = float(err[i] @ np.linalg.solve(P[i], err[i]))
        except np.linalg.LinAlgError:
            pass
    return out


def _hold(t_ns, t_ref, y, default):
    """Zero-order hold of ``y`` (value from each stamp on); ``default`` before the first stamp."""
    k = np.searchsorted(t_ref, t_ns, side='right') - 1
    out = np.where(k[:, None] >= 0, y[np.clip(k, 0, None)], default)
    return out


def _effective_sensor_errors(reader: BagReader, sim: dict, ep_t: np.ndarray,
                             scale_factor_states: bool = False):
    """``((M_a - I) f_b, (M_g - I) omega_b)`` averaged over each filter epoch (ending at ``ep_t``),
    from the simulator's scale-factor/misalignment parameters and the raw IMU; None without them.
    With ``scale_factor_states`` the diagonal (scale factors) is left out: the filter estimates it."""
    from limu_damping.core.sim.imu_model import misalignment_matrix
    keys = ('accel_scale_factor_ppm', 'accel_misalignment_arcsec', 'gyro_scale_factor_ppm',
            'gyro_misalignment_arcsec')
    if not all(k in sim for k in keys) or '/limu/imu/raw' not in reader.topics or ep_t.size < 2:
        return None
    arcsec = np.radians(1.0) / 3600.0
    sf = 0.0 if scale_factor_states else 1e-6
    dM_a = misalignment_matrix(np.asarray(sim[keys[0]]) * sf, np.asarray(sim[keys[1]]) * arcsec)
    dM_g = misalignment_matrix(np.asarray(sim[keys[2]]) * sf, np.asarray(sim[keys[3]]) * arcsec)
    imu = reader.read_imu('/limu/imu/raw')
    t = imu.t_ns
    # epoch means of the measured rates (the true ones to ~1e-4 relative: enough for a correction)
    edges = np.searchsorted(t, np.concatenate([[ep_t[0] - (ep_t[1] - ep_t[0])], ep_t]), side='right')
    cf = np.vstack([np.zeros((1, 3)), np.cumsum(imu.linear_acceleration, axis=0)])
    cw = np.vstack([np.zeros((1, 3)), np.cumsum(imu.angular_velocity, axis=0)])
    n = np.maximum(np.diff(edges), 1)[:, None]
    f_b = (cf[edges[1:]] - cf[edges[:-1]]) / n
    w_b = (cw[edges[1:]] - cw[edges[:-1]]) / n
    eye = np.eye(3)
    return f_b @ (dM_a - eye).T, w_b @ (dM_g - eye).T


def primary_compensation(reader: BagReader, prim_cfg: dict):
    """``(t_ns, rad/s (m, 3))`` of the compensation the primary applied to the stream from each
    epoch close on, or None when it applied none. From the record ``process`` writes
    (:data:`~limu_damping.offline.process.PRIMARY_COMPENSATION_TOPIC`); without it (a live
    recording) the published total estimate /limu/drift, which is what was removed for
    ``K_omega = 1`` (its residual is zero after each update), and nothing for ``K_omega = 0``."""
    if PRIMARY_COMPENSATION_TOPIC in reader.topics:
        c = reader.read_vector3(PRIMARY_COMPENSATION_TOPIC)
        return c['t_ns'], c['xyz']
    if float(prim_cfg.get('K_omega', 1.0)) == 0.0:
        return None
    topic = prim_cfg.get('drift_topic', '/limu/drift')
    if topic not in reader.topics:
        return None
    d = reader.read_vector3(topic)
    return d['t_ns'], d['xyz']


def _rms(x, axis=0):
    x = np.asarray(x)
    return np.sqrt(np.mean(np.square(x), axis=axis)) if x.size else np.full(x.shape[1:], np.nan)


def _interp(t_ns, t_ref, y):
    return np.stack([np.interp(t_ns, t_ref, y[:, j]) for j in range(y.shape[1])], axis=1)


#: Metric names per requirement (listed as not available, with the reason, when it is missing).
NEEDS = {
    'velocity': ('secondary.velocity_rms_mps', 'secondary.velocity_rms_enu_mps'),
    'attitude': ('secondary.attitude_rms_deg', 'secondary.heading_rms_deg'),
    'outage': ('secondary.max_outage_drift_m',),
    'epochs': ('secondary.anees_nav9', 'secondary.epochs'),
    'sensor_truth': ('secondary.anees', 'secondary.anees_plain_bias_truth',
                     'secondary.anees_blocks'),
    'innovations': ('secondary.gps_flagged',),
    'lambda': ('secondary.lambda_final',),
}
NEEDS['reference'] = (('secondary.horizontal_rms_m', 'secondary.vertical_rms_m')
                      + NEEDS['velocity'] + NEEDS['attitude'] + NEEDS['outage'] + NEEDS['epochs']
                      + NEEDS['sensor_truth'])
LIVE_RECORDS = ('the bag has no {} (the evaluation records only `limu-damping process` writes; a '
                'live recording has none)')


def _sensor_truth(reader: BagReader, sim: dict):
    """The simulator's /limu/truth/drift and /limu/truth/accel_bias, or why they are missing."""
    for topic in ('/limu/truth/drift', '/limu/truth/accel_bias'):
        if topic not in reader.topics:
            return None, f'the bag has no {topic} (simulator truth)'
    if not sim:
        return None, 'the bag has no simulator parameters'
    return (reader.read_vector3('/limu/truth/drift'),
            reader.read_vector3('/limu/truth/accel_bias')), None


def _record_metrics(reader: BagReader, m: dict, na: dict):
    """GPS updates flagged and the final Lambda from the evaluation records of ``process`` (absent
    from a live recording: named in ``na``); returns the Lambda trace and the flagged stamps."""
    lam_t, lam = read_float64_records(reader, SECONDARY_LAMBDA_TOPIC)
    in_t, inn = read_float64_records(reader, SECONDARY_INNOVATION_TOPIC)
    flagged_t = in_t[(inn[:, 0] == 0) & (inn[:, 1] > 0)] if in_t.size else np.zeros(0, np.int64)
    if SECONDARY_INNOVATION_TOPIC in reader.topics:
        m['secondary.gps_flagged'] = int(flagged_t.size)
    else:
        na['secondary.gps_flagged'] = LIVE_RECORDS.format(SECONDARY_INNOVATION_TOPIC)
    if lam.size:
        m['secondary.lambda_final'] = lam[-1].tolist()
    else:
        na['secondary.lambda_final'] = LIVE_RECORDS.format(SECONDARY_LAMBDA_TOPIC)
    return lam_t, lam, flagged_t


def _plot_lambda(lam_t, lam, sec_cfg: dict, t0: int, plots_dir: Path) -> None:
    plots.traces((lam_t - t0) * 1e-9, lam, LAMBDA_LABELS[:lam.shape[1]], 'Λ (per filter period)',
                 f"Damping coefficients Λ ({sec_cfg.get('damping_mode', '?')})",
                 plots_dir / 'secondary_lambda.png')


def evaluate_secondary(reader: BagReader, plots_dir: Path | None, fault_events=(),
                       reference: ReferenceSeries | None = None, na: dict | None = None) -> dict:
    """``secondary.*`` metrics of a processed bag against ``reference`` (default: the simulator's
    truth, :func:`~limu_damping.offline.reference.simulator_truth_reference`) and, with
    ``plots_dir``, the error/bound, Lambda and NEES plots (see the module docstring). What cannot be
    computed (no velocity or attitude in the reference, no sensor truth, no per-epoch records of a
    live recording, no GPS outage) is left out and named in ``na`` with the reason (:data:`NEEDS`).
    ``fault_events`` (:class:`~limu_damping.offline.fault_events.FaultEvent` s, from the recorded
    /diagnostics) are shaded on the position-error plot."""
    na = {} if na is None else na
    cfg = read_custom_json(reader, PROCESSING_KEY)
    sim = read_custom_json(reader, SIMULATOR_KEY)
    sec_cfg = cfg.get('secondary', {})
    odom_topic = sec_cfg.get('odometry_topic', '/limu/nav/odometry')
    origin = cfg.get('nav_origin_lla')
    m: dict = {}
    if odom_topic not in reader.topics or origin is None:
        na['secondary.*'] = (f'the bag has no {odom_topic} (processed without the secondary level)'
                             if odom_topic not in reader.topics else
                             'the bag has no navigation origin (nav_origin_lla: not written by '
                             '`limu-damping process`)')
        return m
    lam_t, lam, flagged_t = _record_metrics(reader, m, na)
    fix_t = reader.read_navsatfix('/gps/fix')['t_ns'] if '/gps/fix' in reader.topics else np.zeros(0)
    outages = gps_outages(fix_t)
    m['secondary.outages_s'] = [(b - a) * 1e-9 for a, b in outages]
    if reference is None:
        reference = simulator_truth_reference(reader)
    if reference is None:
        for name in NEEDS['reference']:
            na[name] = ('no reference: the bag has no simulator truth; give --reference-topic or '
                        '--reference-file')
        od_t = reader.read_odometry(odom_topic)['t_ns']
        m['secondary.outputs'] = int(od_t.size)
        if plots_dir is not None and lam.size and od_t.size:
            _plot_lambda(lam_t, lam, sec_cfg, int(od_t[0]), Path(plots_dir))
        return m
    track = ReferenceTrack(reference)

    # -- output-rate solutions (what the node publishes), at the reference interpolated to them
    od = reader.read_odometry(odom_topic)
    keep = track.covers(od['t_ns'])
    if not keep.any():
        raise ReferenceError(
            f'the reference ({reference.source}: {track.t[0] * 1e-9:.3f} .. '
            f'{track.t[-1] * 1e-9:.3f} s) does not overlap the navigation outputs '
            f'({od["t_ns"][0] * 1e-9:.3f} .. {od["t_ns"][-1] * 1e-9:.3f} s): check the time '
            'base (--reference-time-offset)')
    t = od['t_ns'][keep]
    lla_est = np.asarray(earth.enu_to_lla(od['pos_n'][keep], np.asarray(origin))).reshape(-1, 3)
    rot_est = Rotation.from_quat(od['quat_nb'][keep])
    vel_est = rot_est.apply(od['vel_b'][keep])
    lla_true, vel_true, q_true = track.at(t)
    dpos = position_error_enu(lla_est, lla_true)
    dvel = None if vel_true is None else vel_est - vel_true
    datt = None if q_true is None else attitude_errors_rph(od['quat_nb'][keep], q_true)
    inside = in_windows(t, outages)
    gps_ok = ~inside
    hor = np.linalg.norm(dpos[:, :2], axis=1)
    m['secondary.horizontal_rms_m'] = float(_rms(hor[gps_ok]))
    m['secondary.vertical_rms_m'] = float(_rms(dpos[gps_ok, 2]))
    if dvel is not None:
        m['secondary.velocity_rms_mps'] = float(_rms(np.linalg.norm(dvel[gps_ok], axis=1)))
        m['secondary.velocity_rms_enu_mps'] = _rms(dvel[gps_ok]).tolist()
    else:
        for name in NEEDS['velocity']:
            na[name] = f'the reference ({reference.source}) has no velocity'
    if datt is not None:
        m['secondary.attitude_rms_deg'] = np.degrees(_rms(datt[gps_ok])).tolist()
        m['secondary.heading_rms_deg'] = m['secondary.attitude_rms_deg'][2]
    else:
        for name in NEEDS['attitude']:
            na[name] = f'the reference ({reference.source}) has no attitude'
    if inside.any():
        m['secondary.max_outage_drift_m'] = float(hor[inside].max())
    else:
        na['secondary.max_outage_drift_m'] = ('no GPS outage (a gap in /gps/fix longer than '
                                              f'{OUTAGE_PERIODS:g} fix intervals) while navigating')
    m['secondary.outputs'] = int(t.size)
    m['secondary.outputs_outside_reference'] = int(np.count_nonzero(~keep))

    # -- per-epoch state + covariance: NEES against the reference (navigation states) and the
    # simulator's sensor truth (all 15)
    ep_t, ep = read_float64_records(reader, SECONDARY_EPOCH_TOPIC)
    anees, nees_t = float('nan'), None
    sensor, sensor_why = _sensor_truth(reader, sim)
    if ep_t.size:
        sel = track.covers(ep_t)
        ep_t, ep = ep_t[sel], ep[sel]
    if not ep_t.size:
        why = (LIVE_RECORDS.format(SECONDARY_EPOCH_TOPIC)
               if SECONDARY_EPOCH_TOPIC not in reader.topics
               else 'no filter epoch inside the reference')
        for name in NEEDS['epochs'] + NEEDS['sensor_truth']:
            na[name] = why
    elif vel_true is None or q_true is None:
        for name in NEEDS['epochs'] + NEEDS['sensor_truth']:
            na[name] = f'the reference ({reference.source}) has no velocity or attitude'
    else:
        lla_tr, vel_tr, q_tr = track.at(ep_t)
        P = ep[:, 16:16 + 225].reshape(-1, N_STATES, N_STATES)
        # navigation part: corrected minus true
        err = np.zeros((ep_t.size, N_STATES))
        err[:, :9] = np.concatenate([position_error_enu(ep[:, 0:3], lla_tr), ep[:, 3:6] - vel_tr,
                                     psi_error(ep[:, 6:10], q_tr)], axis=1)
        m['secondary.anees_nav9'] = float(np.nanmean(nees(err[:, :9], P[:, :9, :9])))
        m['secondary.epochs'] = int(ep_t.size)
        if sensor is None:
            for name in NEEDS['sensor_truth']:
                na[name] = sensor_why
        else:
            truth_drift, truth_ba = sensor
            # the stream the secondary saw was compensated by the primary: its true gyro drift is
            # the truth minus what the primary removed (held between its epochs)
            drift_true = _interp(ep_t, truth_drift['t_ns'], truth_drift['xyz'])
            removed = primary_compensation(reader, cfg.get('primary', {}))
            if removed is not None:
                drift_true = drift_true - _hold(ep_t, removed[0], removed[1], np.zeros(3))
            ba_true = _interp(ep_t, truth_ba['t_ns'], truth_ba['xyz'])
            # sensor part: true minus estimated (core docstring)
            err[:, 9:15] = np.concatenate([ba_true - ep[:, 13:16], drift_true - ep[:, 10:13]],
                                          axis=1)
            m['secondary.anees_plain_bias_truth'] = float(np.nanmean(nees(err, P)))
            # The filter has no scale-factor/misalignment states: its accelerometer-bias states
            # carry the quasi-constant (M_a - I) f_b (gravity dominates f_b) on top of b: that is
            # the truth they estimate. Not so for the gyros: (M_g - I) omega_b changes with every
            # turn, faster than the bias states follow (it goes into psi instead), so the gyro
            # truth stays the drift (measured on a 300 s vehicle run: accel-bias block ANEES 8.0 ->
            # 2.2; gyro block 1.0, 23 if folded in).
            eff = _effective_sensor_errors(reader, sim, ep_t,
                                           bool(sec_cfg.get('scale_factor_states')))
            if eff is not None:
                err[:, 9:12] += eff[0]
            nees_t = nees(err, P)
            anees = float(np.nanmean(nees_t))
            m['secondary.anees'] = anees
            # per block (3 when consistent): shows which states carry an inconsistency; the
            # simulated scale-factor and misalignment errors enter the bias states but not the
            # bias truth
            m['secondary.anees_blocks'] = {
                name: float(np.nanmean(nees(err[:, sl], P[:, sl, sl])))
                for name, sl in (('pos', slice(0, 3)), ('vel', slice(3, 6)), ('att', slice(6, 9)),
                                 ('accel_bias', slice(9, 12)), ('gyro_bias', slice(12, 15)))}

    if plots_dir is not None and t.size:
        plots_dir = Path(plots_dir)
        t0 = int(t[0])
        ts = (t - t0) * 1e-9
        pc = od['pose_covariance'][keep].reshape(-1, 6, 6)
        tc = od['twist_covariance'][keep].reshape(-1, 6, 6)
        sig_pos = np.sqrt(np.maximum(pc[:, [0, 1, 2], [0, 1, 2]], 0.0))
        R_nb = rot_est.as_matrix()
        cov_vn = R_nb @ tc[:, :3, :3] @ np.transpose(R_nb, (0, 2, 1))
        sig_vel = np.sqrt(np.maximum(cov_vn[:, [0, 1, 2], [0, 1, 2]], 0.0))
        sig_att = np.sqrt(np.maximum(pc[:, [3, 4, 5], [3, 4, 5]], 0.0))
        # roll/pitch/heading sigmas: the level (E, N) tilt sigmas and the Up one (heading)
        sig_rph = np.stack([np.hypot(sig_att[:, 0], sig_att[:, 1]) / np.sqrt(2.0),
                            np.hypot(sig_att[:, 0], sig_att[:, 1]) / np.sqrt(2.0), sig_att[:, 2]],
                           axis=1)
        mk = (flagged_t - t0) * 1e-9
        # a live recording has no innovation records: no markers, and the title does not promise any
        title = ('Secondary: position error with ±3σ (x: GPS fix flagged as outlier)' if mk.size
                 else 'Secondary: position error with ±3σ')
        # the nodes' flagged faults (not the alignment / waiting states: those precede the outputs)
        spans = [((e.t_first_report_ns - t0) * 1e-9, (e.t_last_report_ns - t0) * 1e-9, e.kind)
                 for e in fault_events if e.level in ('WARN', 'ERROR') and e.t_last_report_ns > t0
                 and not e.kind.startswith(('aligning', 'waiting'))
                 and (e.t_first_report_ns - t0) * 1e-9 <= ts[-1]]   # not after the outputs end
        plots.error_with_bounds(ts, dpos, sig_pos, ('E', 'N', 'U'), 'm', title,
                                plots_dir / 'secondary_position_error.png', mk, 'GPS outlier flagged',
                                spans=spans)
        if dvel is not None:
            plots.error_with_bounds(ts, dvel, sig_vel, ('vE', 'vN', 'vU'), 'm/s',
                                    'Secondary: velocity error with ±3σ',
                                    plots_dir / 'secondary_velocity_error.png')
        if datt is not None:
            plots.error_with_bounds(ts, np.degrees(datt), np.degrees(sig_rph),
                                    ('roll', 'pitch', 'heading'), 'deg',
                                    'Secondary: attitude error with ±3σ',
                                    plots_dir / 'secondary_attitude_error.png')
        if lam.size:
            _plot_lambda(lam_t, lam, sec_cfg, t0, plots_dir)
        if nees_t is not None:
            plots.traces((ep_t - t0) * 1e-9, np.stack([nees_t, np.full(nees_t.size, 15.0)], axis=1),
                         ('NEES (15 states)', 'consistent mean = 15'), 'NEES',
                         f'Secondary: NEES against truth (ANEES {anees:.1f})',
                         plots_dir / 'secondary_nees.png')
    return m
