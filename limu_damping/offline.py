"""Offline processing of a bag with the same core objects the nodes use (no ROS graph).

``limu-damping process`` calls :func:`process_bag`; ``evaluate`` reads what it wrote. The primary level
is fed the bag's IMU in large blocks: :class:`~limu_damping.core.primary.PrimaryProcessor` gives the
same numbers for any split of the input (tested), so this equals the node fed one message at a time.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import json

import numpy as np

from limu_damping.core.imu_stream import increments_from_rates, sample_intervals_ns
from limu_damping.core.primary import PrimaryProcessor
from limu_damping.io.bag import BagReader, BagWriter
from limu_damping.params import primary as primary_params
from limu_damping.params.spec import load_params

#: Extra topics written by ``process`` for evaluation only (not published by the nodes).
FREE_RUN_PREFIX = '/limu/eval/free_run'
OPEN_LOOP_PREFIX = '/limu/eval/open_loop'
#: metadata.yaml custom_data keys: the parameters that made the bag and those that processed it.
SIMULATOR_KEY = 'limu_damping.simulator_params'
PROCESSING_KEY = 'limu_damping.processing'
BLOCK = 200_000


def primary_values(params_file=None, overrides=None) -> dict[str, Any]:
    """Validated primary parameters: defaults <- config/primary.yaml <- file <- overrides."""
    return load_params(primary_params.PRIMARY_SPECS, 'primary_processing', 'primary.yaml',
                       params_file, overrides)


def stream_intervals(values: dict[str, Any]) -> tuple[int, int]:
    """Nominal sample interval and gap threshold (ns) from primary parameter values."""
    nominal_dt_ns = int(round(1e9 / values['imu_rate_hz']))
    return nominal_dt_ns, int(round(values['gap_factor'] * nominal_dt_ns))


@dataclass
class PrimaryRun:
    """Output of one primary pass over whole arrays."""

    t_ns: np.ndarray
    dtheta_b: np.ndarray
    dv_b: np.ndarray
    drift_t_ns: np.ndarray
    drift_b: np.ndarray
    drift_sigma_b: np.ndarray
    stationary: np.ndarray
    status: dict = field(default_factory=dict)
    n_rejected: int = 0


def run_primary(values: dict[str, Any], t_ns, dtheta_b, dv_b, progress=None) -> PrimaryRun:
    """Run :class:`PrimaryProcessor` over whole arrays in blocks (``progress``: a tqdm or None)."""
    proc = PrimaryProcessor(primary_params.to_core(values))
    outs, events, rejected = [], [], 0
    for a in range(0, len(t_ns), BLOCK):
        out = proc.process(t_ns[a:a + BLOCK], dtheta_b[a:a + BLOCK], dv_b[a:a + BLOCK])
        outs.append(out)
        events.extend(out.drift_events)
        rejected += out.n_rejected
        if progress is not None:
            progress.update(min(BLOCK, len(t_ns) - a))
    cat = lambda name, shape: (np.concatenate([getattr(o, name) for o in outs])  # noqa: E731
                               if outs else np.zeros(shape))
    return PrimaryRun(
        t_ns=cat('t_ns', (0,)).astype(np.int64), dtheta_b=cat('dtheta_b', (0, 3)),
        dv_b=cat('dv_b', (0, 3)),
        drift_t_ns=np.array([e.t_ns for e in events], np.int64),
        drift_b=np.array([e.drift_b for e in events]).reshape(-1, 3),
        drift_sigma_b=np.array([e.sigma_b for e in events]).reshape(-1, 3),
        stationary=np.array([e.stationary for e in events], bool),
        status=proc.status(), n_rejected=rejected)


def write_primary(writer: BagWriter, run: PrimaryRun, *, imu_topic: str, drift_topic: str,
                  frame_id: str, nominal_dt_ns: int, gap_ns: int) -> None:
    """Write corrected Imu (rates = increment / interval, the input's rule) and drift estimates."""
    if run.t_ns.size:
        dt_s = sample_intervals_ns(run.t_ns, nominal_dt_ns, gap_ns)[:, None] * 1e-9
        writer.write_imu(run.t_ns, run.dtheta_b / dt_s, run.dv_b / dt_s, topic=imu_topic,
                         frame_id=frame_id)
    if run.drift_t_ns.size:
        writer.write_vector3(run.drift_t_ns, run.drift_b, topic=drift_topic, frame_id=frame_id)


def copy_topics(reader: BagReader, writer: BagWriter, topics=None) -> None:
    """Copy topics unchanged (bulk for fixed-size records, else message by message)."""
    for topic, info in reader.topics.items():
        if topics is not None and topic not in topics:
            continue
        t_ns, rec = reader.read_records(topic)
        if isinstance(rec, np.ndarray):
            writer.write_records(topic, t_ns, rec, info.msgtype)
        else:
            for t, data in zip(t_ns, rec):
                writer.write_raw(topic, int(t), data, info.msgtype)


def read_custom_json(reader: BagReader, key: str) -> dict:
    """A JSON document stored in the bag's metadata.yaml custom_data under ``key``, or {}."""
    text = reader.custom_data.get(key)
    return json.loads(text) if text else {}


def process_bag(bag: str | Path, out: str | Path, *, params_file=None, overrides=None,
                calibration_s: float = 600.0, overwrite: bool = False, variants: bool = True,
                progress: bool = True, secondary_enabled: bool = True) -> dict:
    """Primary processing of ``bag`` into a new bag ``out`` (input topics + outputs); returns a summary.

    Besides the node's outputs it writes, for evaluation, the free-run variant (the invariant used
    only during the first ``calibration_s``) under :data:`FREE_RUN_PREFIX` and the open-loop variant
    (K_omega = 0) under :data:`OPEN_LOOP_PREFIX`, and the parameters used in metadata.yaml
    custom_data (:data:`PROCESSING_KEY`). When the bag has /gps/fix (and ``secondary_enabled``), the
    secondary level runs over the corrected IMU + GPS (:func:`run_secondary`) and its outputs and
    evaluation records are written (:func:`write_secondary`); ``overrides`` are split by
    :func:`split_overrides` and ``params_file`` may carry a ``secondary_processing`` section.
    """
    from tqdm import tqdm

    overrides, sec_overrides = split_overrides(overrides)
    values = primary_values(params_file, overrides)
    with BagReader(bag) as reader:
        imu = reader.read_imu(values['input_topic'])
        nominal_dt_ns, gap_ns = stream_intervals(values)
        dtheta = increments_from_rates(imu.t_ns, imu.angular_velocity, nominal_dt_ns, gap_ns)
        dv = increments_from_rates(imu.t_ns, imu.linear_acceleration, nominal_dt_ns, gap_ns)
        passes = [('main', values)]
        if variants:
            passes.append(('free_run', dict(values, invariant_until_s=float(calibration_s))))
            passes.append(('open_loop', dict(values, K_omega=0.0)))
        runs = {}
        bar = tqdm(total=len(imu.t_ns) * len(passes), unit='sample', unit_scale=True,
                   desc='primary', disable=not progress)
        for name, vals in passes:
            runs[name] = run_primary(vals, imu.t_ns, dtheta, dv, progress=bar)
        bar.close()
        secondary = None
        if secondary_enabled and '/gps/fix' in reader.topics:
            # the secondary level over the corrected IMU + GPS (what the secondary node would see)
            fix = reader.read_navsatfix('/gps/fix')
            vel = reader.read_twist_cov('/gps/vel') if '/gps/vel' in reader.topics else None
            ok = np.flatnonzero(np.all(np.isfinite(fix['lla']), axis=1) & (fix['status'] >= 0))
            sec_values = secondary_values(params_file, sec_overrides,
                                          fix['lla'][ok[0]] if ok.size else None)
            secondary = (sec_values, run_secondary(sec_values, runs['main'].t_ns, runs['main'].dtheta_b,
                                                   runs['main'].dv_b, fix, vel))
        with BagWriter(out, overwrite=overwrite) as writer:
            copy_topics(reader, writer)
            main = runs['main']
            write_primary(writer, main, imu_topic=values['output_topic'],
                          drift_topic=values['drift_topic'], frame_id=imu.frame_id,
                          nominal_dt_ns=nominal_dt_ns, gap_ns=gap_ns)
            for name, prefix in (('free_run', FREE_RUN_PREFIX), ('open_loop', OPEN_LOOP_PREFIX)):
                if name in runs:
                    write_primary(writer, runs[name], imu_topic=prefix + '/imu/corrected',
                                  drift_topic=prefix + '/drift', frame_id=imu.frame_id,
                                  nominal_dt_ns=nominal_dt_ns, gap_ns=gap_ns)
            for key, value in reader.custom_data.items():
                writer.set_custom_data(key, value)
            doc = {'primary': values, 'calibration_s': float(calibration_s), 'source_bag': str(bag)}
            if secondary is not None:
                origin = write_secondary(writer, secondary[0], secondary[1], main.t_ns, main.dtheta_b,
                                         nominal_dt_ns)
                doc['secondary'] = secondary[0]
                doc['nav_origin_lla'] = None if origin is None else origin.tolist()
            writer.set_custom_data(PROCESSING_KEY, json.dumps(doc, sort_keys=True))
    summary = {'samples': int(len(imu.t_ns)), 'accepted': int(main.t_ns.size),
               'rejected': int(main.n_rejected), 'epochs': int(main.drift_t_ns.size)}
    if secondary is not None:
        summary['secondary'] = {'outputs': int(secondary[1][0].t_ns.size),
                                'epochs': int(len(secondary[1][1]['t_ns'])),
                                'counts': secondary[1][4]['counts']}
    return summary


# ------------------------------------------------------------------ secondary level (issue 4)

#: Evaluation topics of the secondary pass (std_msgs/Float64MultiArray, bag time = the epoch stamp).
SECONDARY_EPOCH_TOPIC = '/limu/eval/secondary/epoch'
SECONDARY_LAMBDA_TOPIC = '/limu/eval/secondary/lambda'
SECONDARY_INNOVATION_TOPIC = '/limu/eval/secondary/innovation'
#: Field layout of one epoch record: corrected lla (rad, rad, m), vel_n, quat_nb (xyzw), total gyro
#: and accelerometer bias estimates, then the 15x15 error covariance row-major.
EPOCH_FIELDS = 'lla3_veln3_quatnb4_bg3_ba3_P15x15'
EPOCH_LEN = 16 + 225
#: One innovation record: kind (0 pos, 1 vel), flagged (0/1), nis, innovation (3), beta (3).
INNOVATION_FIELDS = 'kind_flagged_nis_innov3_beta3'


def split_overrides(overrides) -> tuple[dict, dict]:
    """``--set`` overrides -> (primary, secondary). ``primary.X`` / ``secondary.X`` select a level;
    a bare name goes to the secondary level only if it is a secondary parameter and not a primary one
    (``robust_kind`` and ``covariance_form`` exist in both: bare means primary, as before)."""
    from limu_damping.params.secondary import SECONDARY_SPECS
    prim_names = {s.name for s in primary_params.PRIMARY_SPECS}
    sec_names = {s.name for s in SECONDARY_SPECS}
    prim, sec = {}, {}
    for name, value in dict(overrides or {}).items():
        if name.startswith('secondary.'):
            sec[name[len('secondary.'):]] = value
        elif name.startswith('primary.'):
            prim[name[len('primary.'):]] = value
        elif name in sec_names and name not in prim_names:
            sec[name] = value
        else:
            prim[name] = value
    return prim, sec


def secondary_values(params_file=None, overrides=None, gps_lla0=None) -> dict[str, Any]:
    """Validated secondary parameters (defaults <- config/secondary.yaml <- file <- overrides).

    The initial position, per parameter (``initial_lat_deg``, ``initial_lon_deg``,
    ``initial_alt_m``): a value set in ``params_file`` (its ``secondary_processing`` or ``/**``
    section) or in ``overrides`` wins; otherwise the first valid GPS fix ``gps_lla0`` (rad, rad, m)
    replaces the shipped default (the gyrocompassing needs the latitude of the bag, not of the
    config file). What the processor then starts from depends on ``alignment``: ``parameters``
    starts exactly there; ``stationary`` starts at the mean of the valid fixes received during the
    alignment when there are any (the parameters are then only the latitude of the gyrocompassing
    and the fallback without fixes), see :meth:`SecondaryProcessor._align`."""
    from limu_damping.params.secondary import SECONDARY_SPECS
    from limu_damping.params.spec import load_yaml_params
    over = dict(overrides or {})
    if gps_lla0 is not None:
        user = set(over) | (set(load_yaml_params(params_file, 'secondary_processing'))
                            if params_file else set())
        for name, v in zip(('initial_lat_deg', 'initial_lon_deg', 'initial_alt_m'),
                           (np.degrees(gps_lla0[0]), np.degrees(gps_lla0[1]), gps_lla0[2])):
            if name not in user:
                over[name] = float(v)
    return load_params(SECONDARY_SPECS, 'secondary_processing', 'secondary.yaml', params_file, over)


def run_secondary(values: dict[str, Any], t_ns, dtheta_b, dv_b, fix: dict, vel: dict | None):
    """:class:`SecondaryProcessor` over whole arrays: every GPS message first (batch use, see the
    core's docstring), then the IMU in blocks. Returns ``(outputs, epochs, (lam_t, lam), innovations,
    diagnostics)``."""
    from limu_damping.core.secondary import SecondaryProcessor
    from limu_damping.params import secondary as secondary_params
    sec = SecondaryProcessor(secondary_params.to_core(values))
    ok = np.all(np.isfinite(fix['lla']), axis=1) & (fix['status'] >= 0)
    cov = fix['position_covariance'].reshape(-1, 3, 3).diagonal(axis1=1, axis2=2)
    sig = np.sqrt(np.where(cov > 0, cov, np.nan))
    sig = np.where(np.isfinite(sig), sig, np.array([5.0, 5.0, 8.0]))     # the node's fallback
    sec.add_gps_fix(fix['t_ns'][ok], fix['lla'][ok], sig[ok], fix['status'][ok])
    if vel is not None and len(vel['t_ns']):
        vcov = vel['covariance'][:, [0, 7, 14]]
        vsig = np.where(vcov > 0, np.sqrt(np.abs(vcov)), 0.2)
        vok = np.all(np.isfinite(vel['linear']), axis=1)
        sec.add_gps_vel(vel['t_ns'][vok], vel['linear'][vok], vsig[vok])
    for a in range(0, len(t_ns), BLOCK):
        sec.add_imu(t_ns[a:a + BLOCK], dtheta_b[a:a + BLOCK], dv_b[a:a + BLOCK])
    sec.flush()
    return (sec.outputs(), sec.epoch_solutions(), sec.lambda_trace(), sec.innovations(),
            sec.diagnostics())


def write_secondary(writer: BagWriter, values: dict[str, Any], result, imu_t_ns, dtheta_b,
                    nominal_dt_ns: int) -> np.ndarray | None:
    """Write the node's outputs (odometry ENU about the first solution, twist in body; fix; biases)
    and the evaluation topics; returns the odometry origin lla (None without outputs)."""
    from rosbags.typesys import Stores, get_typestore
    from scipy.spatial.transform import Rotation

    from limu_damping.core.earth import lla_to_enu
    out, ep, (lam_t, lam), innov, _ = result
    types = get_typestore(Stores.ROS2_JAZZY).types
    F64, DIM = types['std_msgs/msg/Float64MultiArray'], types['std_msgs/msg/MultiArrayDimension']
    LAYOUT = types['std_msgs/msg/MultiArrayLayout']

    def f64(label, row):
        row = np.asarray(row, np.float64)
        return F64(layout=LAYOUT(dim=[DIM(label=label, size=row.size, stride=row.size)],
                                 data_offset=0), data=row)

    origin = None
    good = (np.all(np.isfinite(out.lla), axis=1) & np.all(np.isfinite(out.vel_n), axis=1)
            & np.all(np.isfinite(out.quat_nb), axis=1))
    if good.any():
        t = out.t_ns[good]
        lla, vel_n, q = out.lla[good], out.vel_n[good], out.quat_nb[good]
        sig = np.where(np.isfinite(out.sigma[good]), out.sigma[good], 0.0)
        origin = lla[0].copy()
        pos_n = np.asarray(lla_to_enu(lla, origin)).reshape(-1, 3)
        R_bn = Rotation.from_quat(q).inv()
        vel_b = R_bn.apply(vel_n)
        # body rate: the corrected increment of the sample at the output stamp / its interval
        k = np.clip(np.searchsorted(imu_t_ns, t), 1, len(imu_t_ns) - 1)
        omega_b = dtheta_b[k] / (np.diff(imu_t_ns)[k - 1, None] * 1e-9)
        n = t.size
        pose_cov = np.zeros((n, 6, 6))
        pose_cov[:, [0, 1, 2], [0, 1, 2]] = sig[:, 0:3] ** 2
        pose_cov[:, [3, 4, 5], [3, 4, 5]] = sig[:, 6:9] ** 2
        M = R_bn.as_matrix()
        twist_cov = np.zeros((n, 6, 6))
        twist_cov[:, :3, :3] = M @ (sig[:, 3:6, None] ** 2 * np.eye(3)) @ np.transpose(M, (0, 2, 1))
        twist_cov[:, [3, 4, 5], [3, 4, 5]] = 1e-12
        writer.write_odometry(t, pos_n, q, vel_b, omega_b, topic=values['odometry_topic'],
                              frame_id=values['world_frame_id'], child_frame_id=values['body_frame_id'],
                              pose_covariance=pose_cov.reshape(n, 36),
                              twist_covariance=twist_cov.reshape(n, 36))
        writer.write_navsatfix(t, lla, sig[:, 0:3], topic=values['fix_topic'],
                               frame_id=values['body_frame_id'])
        writer.write_vector3(t, out.gyro_bias_b[good], topic=values['gyro_bias_topic'],
                             frame_id=values['body_frame_id'])
        writer.write_vector3(t, out.accel_bias_b[good], topic=values['accel_bias_topic'],
                             frame_id=values['body_frame_id'])
    for i in range(len(ep['t_ns'])):
        row = np.concatenate([ep['lla'][i], ep['vel_n'][i], ep['quat_nb'][i], ep['gyro_bias_b'][i],
                              ep['accel_bias_b'][i], ep['P'][i].ravel()])
        writer.write_msg(SECONDARY_EPOCH_TOPIC, int(ep['t_ns'][i]), f64(EPOCH_FIELDS, row))
    for i in range(lam_t.size):
        writer.write_msg(SECONDARY_LAMBDA_TOPIC, int(lam_t[i]), f64(f'lambda{lam.shape[1]}', lam[i]))
    for ts, kind, v, beta, flagged, nis in innov:
        row = np.concatenate([[0.0 if kind == 'pos' else 1.0, float(flagged), nis], v, beta])
        writer.write_msg(SECONDARY_INNOVATION_TOPIC, int(ts), f64(INNOVATION_FIELDS, row))
    return origin


def read_float64_records(reader: BagReader, topic: str) -> tuple[np.ndarray, np.ndarray]:
    """``(bag times (m,), rows (m, k))`` of a Float64MultiArray topic written above."""
    rows, ts = [], []
    if topic not in reader.topics:              # e.g. a live recording: the nodes do not publish it
        return np.zeros(0, np.int64), np.zeros((0, 0))
    for _, t, msg in reader.messages([topic]):
        ts.append(t)
        rows.append(np.asarray(msg.data, np.float64))
    if not rows:
        return np.zeros(0, np.int64), np.zeros((0, 0))
    return np.array(ts, np.int64), np.vstack(rows)
