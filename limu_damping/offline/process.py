"""Offline processing of a bag with the same core objects the nodes use (no ROS graph).

``limu-damping process`` calls :func:`process_bag`; ``evaluate`` reads what it wrote. The primary level
is fed the bag's IMU in large blocks: :class:`~limu_damping.core.primary.processor.PrimaryProcessor` gives the
same numbers for any split of the input (tested), so this equals the node fed one message at a time.

Both levels see their input through the nodes' input path (:mod:`limu_damping.core.input.path`,
:mod:`limu_damping.core.input.health`): the messages in the bag's record (log) time order, which is
taken as their arrival order (:func:`read_imu_messages`), the primary's field, value and stamp checks
on the raw Imu, then what the primary node publishes (:func:`~limu_damping.core.input.path.\
primary_published`) through the secondary node's checks, and the GPS checks with a message arriving
after every IMU message logged at or before it. What they rejected is counted in the summary and in
metadata.yaml (:data:`PROCESSING_KEY` ``input_checks``), and so is what the processors themselves
rejected and every state change (``processors``, :func:`processor_events`).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from limu_damping.core.common.imu_rate import probe_stamps, resolve_rate_hz
from limu_damping.core.input.health import GpsInputCheck, field_faults
from limu_damping.core.input.path import ImuInputPath, primary_published
from limu_damping.core.primary.processor import PrimaryProcessor
from limu_damping.io.bag import (
    BagError,
    BagReader,
    BagWriter,
    InputTopicError,
    OutputRefusedError,
)
from limu_damping.io.cdr import imu_bulk
from limu_damping.offline.linked_bag import INPUTS_KEY, input_reference
from limu_damping.params import input_health as health_params
from limu_damping.params import primary as primary_params
from limu_damping.params.profiles import PROFILE_PARAM, SENSOR_PROFILE_SPEC
from limu_damping.params.spec import load_params, select_values

#: Extra topics written by ``process`` for evaluation only (not published by the nodes).
FREE_RUN_PREFIX = '/limu/eval/free_run'
OPEN_LOOP_PREFIX = '/limu/eval/open_loop'
#: the primary's own compensation rates in force (Vector3Stamped, rad/s, from each epoch close on)
PRIMARY_COMPENSATION_TOPIC = '/limu/eval/primary/compensation'
#: metadata.yaml custom_data keys: the parameters that made the bag and those that processed it.
SIMULATOR_KEY = 'limu_damping.simulator_params'
PROCESSING_KEY = 'limu_damping.processing'
BLOCK = 200_000
#: ``secondary.coupling: tight`` runs the two levels as one closed loop (:func:`run_closed_loop`)
TIGHT_COUPLING_OFFLINE = True


def primary_values(params_file=None, overrides=None) -> dict[str, Any]:
    """Validated primary parameters, the node's input checks included
    (:data:`~limu_damping.params.input_health.IMU_HEALTH_SPECS`): defaults <- config/primary.yaml
    <- file <- overrides."""
    return load_params([SENSOR_PROFILE_SPEC, *primary_params.PRIMARY_SPECS,
                        *health_params.IMU_HEALTH_SPECS],
                       'primary_processing', 'primary.yaml', params_file, overrides)


def primary_config_of(values: dict[str, Any]) -> primary_params.PrimaryConfig:
    """The :class:`~limu_damping.params.primary.PrimaryConfig` of primary parameter ``values`` (the
    node's set, :func:`primary_values`)."""
    return primary_params.primary_config(select_values(primary_params.PRIMARY_SPECS, values))


def secondary_config_of(values: dict[str, Any]):
    """The :class:`~limu_damping.params.secondary.SecondaryConfig` of secondary parameter ``values``
    (the node's set, :func:`secondary_values`)."""
    from limu_damping.params import secondary as secondary_params
    return secondary_params.secondary_config(select_values(secondary_params.SECONDARY_SPECS, values))


def primary_input_path(values: dict[str, Any]) -> ImuInputPath:
    """The primary node's IMU input path for primary parameter ``values`` (as the node builds it)."""
    nominal_dt_ns, gap_ns = stream_intervals(values)
    cfg = health_params.to_core(values, nominal_dt_ns * 1e-9, values['time_jump_back_s'])
    return ImuInputPath(cfg, nominal_dt_ns, gap_ns)


def secondary_input_path(values: dict[str, Any]) -> tuple[ImuInputPath, GpsInputCheck]:
    """The secondary node's IMU input path and GPS checks for secondary parameter ``values``."""
    cfg = health_params.to_core(values, 1.0 / values['nominal_imu_rate_hz'], 1.0)
    return (ImuInputPath(cfg, int(round(1e9 / values['nominal_imu_rate_hz'])),
                         int(round(values['max_gap_s'] * 1e9))), GpsInputCheck(cfg))


def stream_intervals(values: dict[str, Any]) -> tuple[int, int]:
    """Nominal sample interval and gap threshold (ns) from primary parameter values (``imu_rate_hz``
    0, auto, not measured yet: :data:`~limu_damping.params.primary.PROVISIONAL_RATE_HZ`)."""
    nominal_dt_ns = int(round(1e9 / (values['imu_rate_hz'] or primary_params.PROVISIONAL_RATE_HZ)))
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
    compensation_b: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


def run_primary(values: dict[str, Any], t_ns, dtheta_b, dv_b, progress=None) -> PrimaryRun:
    """Run :class:`PrimaryProcessor` over whole arrays in blocks (``progress``: a tqdm or None)."""
    proc = PrimaryProcessor(primary_config_of(values))
    outs = []
    for a in range(0, len(t_ns), BLOCK):
        outs.append(proc.process(t_ns[a:a + BLOCK], dtheta_b[a:a + BLOCK], dv_b[a:a + BLOCK]))
        if progress is not None:
            progress.update(min(BLOCK, len(t_ns) - a))
    return primary_run_of(outs, proc)


def primary_run_of(outs: list, proc: PrimaryProcessor) -> PrimaryRun:
    """The :class:`PrimaryRun` of the outputs ``outs`` (in order) of the processor ``proc``."""
    events = [e for o in outs for e in o.drift_events]
    rejected = sum(o.n_rejected for o in outs)
    cat = lambda name, shape: (np.concatenate([getattr(o, name) for o in outs])  # noqa: E731
                               if outs else np.zeros(shape))
    return PrimaryRun(
        t_ns=cat('t_ns', (0,)).astype(np.int64), dtheta_b=cat('dtheta_b', (0, 3)),
        dv_b=cat('dv_b', (0, 3)),
        drift_t_ns=np.array([e.t_ns for e in events], np.int64),
        drift_b=np.array([e.drift_b for e in events]).reshape(-1, 3),
        drift_sigma_b=np.array([e.sigma_b for e in events]).reshape(-1, 3),
        stationary=np.array([e.stationary for e in events], bool),
        status=proc.status(), n_rejected=rejected,
        compensation_b=np.array([e.compensation_b for e in events]).reshape(-1, 3))


def write_primary(writer: BagWriter, run: PrimaryRun, published: tuple, *, imu_topic: str,
                  drift_topic: str, frame_id: str, compensation_topic: str | None = None) -> None:
    """Write the corrected Imu as the node publishes it (``published``: the ``(t_ns, rate_b,
    accel_b, ...)`` of :func:`primary_published` for ``run``: rate = corrected increment / the
    sample's own interval, the input's specific force), the drift estimates and, with
    ``compensation_topic``, the compensation in force after each epoch (for the evaluation)."""
    if published[0].size:
        writer.write_imu(published[0], published[1], published[2], topic=imu_topic,
                         frame_id=frame_id)
    if run.drift_t_ns.size:
        writer.write_vector3(run.drift_t_ns, run.drift_b, topic=drift_topic, frame_id=frame_id)
        if compensation_topic is not None:
            writer.write_vector3(run.drift_t_ns, run.compensation_b, topic=compensation_topic,
                                 frame_id=frame_id)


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


@dataclass
class ImuMessages:
    """The Imu messages of one bag topic in record (log) time order -- the order the nodes receive
    them from a replay -- with each message's frame_id (``frame_ids[frame_index[k]]``); stamps and
    rates as in :class:`~limu_damping.io.cdr.imu_bulk.ImuArrays`; of the orientation and the
    covariances only what the field checks use, ``field_faults`` (n, 2) (bad covariance, non-finite
    orientation: :func:`~limu_damping.core.input.health.field_faults`), formed chunk by chunk (31
    float64 per message, ~0.9 GB per hour at 1 kHz, need not be kept). ``counts``: records dropped
    before decoding (``oversized_message``: longer than the node's limit; ``malformed_message``:
    undecodable)."""

    log_ns: np.ndarray
    t_ns: np.ndarray
    frame_ids: list
    frame_index: np.ndarray
    angular_velocity: np.ndarray
    linear_acceleration: np.ndarray
    field_faults: np.ndarray
    counts: dict = field(default_factory=dict)

    @property
    def frame_id(self) -> str:
        """The first message's frame_id ('' without messages)."""
        return self.frame_ids[int(self.frame_index[0])] if self.t_ns.size else ''


_IMU_FIELDS = ('t_ns', 'angular_velocity', 'linear_acceleration')


def _decode_imu_block(log_t, rec, counts: dict) -> list:
    """``[(log_t, ImuArrays)]`` of one block of records: in bulk when they share a layout and
    frame_id, else record by record (oversized/undecodable ones counted and left out)."""
    from limu_damping.io.cdr.imu_wire import MAX_IMU_BYTES
    if isinstance(rec, np.ndarray):
        if rec.shape[0] == 0:
            return []
        if rec.shape[1] <= MAX_IMU_BYTES:
            try:
                return [(np.asarray(log_t, np.int64), imu_bulk.decode_imu(rec))]
            except ValueError:
                pass                                  # several frame_ids: per record
        rec = [bytes(r) for r in rec]
    out = []
    for lt, r in zip(np.asarray(log_t, np.int64).tolist(), rec):
        if len(r) > MAX_IMU_BYTES:
            counts['oversized_message'] = counts.get('oversized_message', 0) + 1
            continue
        try:
            out.append((np.array([lt], np.int64), imu_bulk.decode_imu([bytes(r)])))
        except Exception:  # noqa: BLE001 - a truncated or garbled record: counted, as the node
            counts['malformed_message'] = counts.get('malformed_message', 0) + 1
    return out


def read_imu_messages(reader: BagReader, topic: str) -> ImuMessages:
    """All Imu messages of ``topic`` (:class:`ImuMessages`), chunk by chunk in bulk when they share
    one record layout, else per record. Not sorted by stamp: the input checks see the stamps in
    arrival order (a stable sort by log time only if the file is not in log-time order)."""
    from limu_damping.io.bag import mcap_fast
    info = require_topic(reader, topic, imu_bulk.IMU_MSGTYPE)
    counts: dict = {}
    n = info.count
    cols = {k: np.empty((n,) + getattr(imu_bulk.decode_imu([]), k).shape[1:],
                        np.int64 if k == 't_ns' else float) for k in _IMU_FIELDS}
    cols['field_faults'] = np.empty((n, 2), bool)
    log_ns, code = np.empty(n, np.int64), np.empty(n, np.int64)
    frame_ids: list = []

    def fill(blocks):
        i = 0
        for lt, rec in blocks:
            for lt_k, a in _decode_imu_block(lt, rec, counts):
                m = len(a)
                if i + m > n:
                    raise BagError(f'bag {reader.path}: more {topic} messages than metadata counts')
                if a.frame_id not in frame_ids:
                    frame_ids.append(a.frame_id)
                for k in _IMU_FIELDS:
                    cols[k][i:i + m] = getattr(a, k)
                cols['field_faults'][i:i + m] = np.stack(field_faults(
                    m, a.orientation, a.orientation_covariance, a.angular_velocity_covariance,
                    a.linear_acceleration_covariance), axis=1)
                log_ns[i:i + m] = lt_k
                code[i:i + m] = frame_ids.index(a.frame_id)
                i += m
        return i

    try:
        i = fill(reader.iter_records(topic, reuse_buffer=True))
    except mcap_fast.NotBulk:                      # records change size in the file: per message
        counts.clear()
        frame_ids.clear()
        i = fill([reader.read_records(topic)])
    if i < n:                                      # undecodable records left out
        cols = {k: v[:i] for k, v in cols.items()}
        log_ns, code = log_ns[:i], code[:i]
    if log_ns.size > 1 and np.any(np.diff(log_ns) < 0):
        order = np.argsort(log_ns, kind='stable')
        log_ns, code = log_ns[order], code[order]
        cols = {k: v[order] for k, v in cols.items()}
    return ImuMessages(log_ns=log_ns, frame_ids=frame_ids, frame_index=code, counts=counts, **cols)


def require_topic(reader: BagReader, topic: str, msgtype: str):
    """The :class:`~limu_damping.io.bag.reader.TopicInfo` of ``topic``, or one line naming what is
    wrong (:class:`~limu_damping.io.bag.topics.InputTopicError`, exit code 2): the topic is missing,
    or it carries another message type."""
    info = reader.topics.get(topic)
    if info is None:
        raise InputTopicError(f'bag {reader.path} has no topic {topic!r} '
                              f'(topics: {", ".join(sorted(reader.topics))})')
    if info.msgtype != msgtype:
        raise InputTopicError(f'bag {reader.path}: topic {topic!r} has type {info.msgtype}, '
                              f'not {msgtype}')
    return info


def read_gps_messages(reader: BagReader, fix_topic: str = '/gps/fix',
                      vel_topic: str | None = '/gps/vel') -> tuple[dict, dict | None]:
    """GPS fix and velocity messages in log-time order with their log times and frame_ids, the
    inputs of :meth:`GpsInputCheck.check_stream`: fix ``t_ns``, ``log_ns``, ``lla`` (rad, rad, m),
    ``pos_var_enu`` (covariance diagonal, m^2), ``status``, ``frame_id``; velocity ``t_ns``,
    ``log_ns``, ``vel_n`` (m/s), ``vel_var`` ((m/s)^2), ``frame_id`` (None without ``vel_topic``)."""
    require_topic(reader, fix_topic, 'sensor_msgs/msg/NavSatFix')
    if vel_topic is not None and vel_topic in reader.topics:
        require_topic(reader, vel_topic, 'geometry_msgs/msg/TwistWithCovarianceStamped')
    log, rec = reader.read_records(fix_topic)
    fix = None
    if not isinstance(rec, list):
        try:
            d = imu_bulk.decode_navsatfix(rec)
            lla = np.c_[np.radians(d['lat_lon_alt_deg'][:, 0]), np.radians(d['lat_lon_alt_deg'][:, 1]),
                        d['lat_lon_alt_deg'][:, 2]].reshape(-1, 3)
            fix = {'t_ns': d['t_ns'], 'lla': lla, 'status': d['status'].astype(np.int64),
                   'pos_var_enu': d['position_covariance'].reshape(-1, 9)[:, [0, 4, 8]],
                   'frame_id': [d['frame_id']] * len(d['t_ns'])}
        except ValueError:
            fix = None                                # several frame_ids: per message
    if fix is None:
        from limu_damping.io.bag.topics import stamp_ns
        msgs = [m for _, _, m in reader.messages([fix_topic])]
        fix = {'t_ns': np.array([stamp_ns(m.header.stamp) for m in msgs], np.int64),
               'lla': np.array([[np.radians(m.latitude), np.radians(m.longitude), m.altitude]
                                for m in msgs], float).reshape(-1, 3),
               'status': np.array([m.status.status for m in msgs], np.int64),
               'pos_var_enu': np.array([m.position_covariance for m in msgs],
                                       float).reshape(-1, 9)[:, [0, 4, 8]],
               'frame_id': [m.header.frame_id for m in msgs]}
    fix['log_ns'] = np.asarray(log, np.int64)
    vel = None
    if vel_topic is not None and vel_topic in reader.topics:
        log, rec = reader.read_records(vel_topic)
        if not isinstance(rec, list):
            try:
                t, fid, d = imu_bulk.decode_stamped_doubles(rec, 42)
                vel = {'t_ns': t, 'vel_n': d[:, 0:3], 'vel_var': d[:, 6:42][:, [0, 7, 14]],
                       'frame_id': [fid] * len(t)}
            except ValueError:
                vel = None
        if vel is None:
            from limu_damping.io.bag.topics import stamp_ns
            msgs = [m for _, _, m in reader.messages([vel_topic])]
            lin = [[m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z]
                   for m in msgs]
            vel = {'t_ns': np.array([stamp_ns(m.header.stamp) for m in msgs], np.int64),
                   'vel_n': np.array(lin, float).reshape(-1, 3),
                   'vel_var': np.array([m.twist.covariance for m in msgs],
                                       float).reshape(-1, 36)[:, [0, 7, 14]],
                   'frame_id': [m.header.frame_id for m in msgs]}
        vel['log_ns'] = np.asarray(log, np.int64)
    return fix, vel


def read_custom_json(reader: BagReader, key: str) -> dict:
    """A JSON document stored in the bag's metadata.yaml custom_data under ``key``, or {}."""
    text = reader.custom_data.get(key)
    return json.loads(text) if text else {}


def process_bag(bag: str | Path, out: str | Path, *, params_file=None, overrides=None,
                calibration_s: float = 600.0, overwrite: bool = False, variants: bool = True,
                progress: bool = True, secondary_enabled: bool = True,
                copy_inputs: bool = False) -> dict:
    """Primary processing of ``bag`` into a new bag ``out`` (the outputs; the input topics too with
    ``copy_inputs``); returns a summary.

    Besides the node's outputs it writes, for evaluation, the free-run variant (the invariant used
    only during the first ``calibration_s``) under :data:`FREE_RUN_PREFIX` and the open-loop variant
    (K_omega = 0) under :data:`OPEN_LOOP_PREFIX`, and in metadata.yaml custom_data
    (:data:`PROCESSING_KEY`) the parameters used, the reference to the input bag
    (:func:`~limu_damping.offline.linked_bag.input_reference`; ``evaluate`` and ``report`` follow
    it), the alignments (:func:`alignment_record`) and the levels' final estimates. When the bag
    has /gps/fix (and ``secondary_enabled``), the secondary level runs over the corrected IMU + GPS
    (:func:`run_secondary`) and its outputs and evaluation records are written
    (:func:`write_secondary`); ``overrides`` are split by
    :func:`split_overrides` and ``params_file`` may carry a ``secondary_processing`` section.
    """
    from tqdm import tqdm

    check_output_against_input(bag, out)
    overrides, sec_overrides = split_overrides(overrides)
    values = primary_values(params_file, overrides)
    writer = BagWriter(out, overwrite=overwrite)       # refuses a bad --out before any work
    with BagReader(bag) as reader:
        tight = (secondary_enabled and '/gps/fix' in reader.topics
                 and secondary_values(params_file, sec_overrides)['coupling'] == 'tight')
        msgs = read_imu_messages(reader, values['input_topic'])
        # the primary node's input path: fields, values, stamp guard, interval rule
        path = primary_input_path(values)
        accept = path.check_fields_arrays(msgs.frame_ids, msgs.frame_index,
                                          faults=msgs.field_faults)
        # the rate from the first stamps past the field checks (auto), or the configured one
        # checked against them, as the node decides it
        rate_hz, rate_text = resolve_rate_hz(values['imu_rate_hz'],
                                             probe_stamps(msgs.t_ns[accept]))
        values = dict(values, imu_rate_hz=rate_hz)
        path.set_rate(*stream_intervals(values))
        released = path.process(msgs.t_ns, msgs.angular_velocity, msgs.linear_acceleration,
                                None if accept.all() else accept)
        path.finish()                                   # the bag's end: held samples counted
        dtheta, dv = released.increments()
        frame_id = path.health.frame_id or msgs.frame_id
        passes = [('main', values)]
        if variants:
            passes.append(('free_run', dict(values, invariant_until_s=float(calibration_s))))
            passes.append(('open_loop', dict(values, K_omega=0.0)))
        runs = {}
        bar = tqdm(total=len(released) * len(passes), unit='sample', unit_scale=True,
                   desc='primary', disable=not progress)
        for name, vals in passes:
            runs[name] = run_primary(vals, released.t_ns, dtheta, dv, progress=bar)
        bar.close()
        main = runs['main']
        # what the primary node publishes (the secondary's input and the written corrected Imu)
        pubs = {name: primary_published(run.t_ns, run.dtheta_b, released)
                for name, run in runs.items()}
        checks = {'primary': {**msgs.counts, **path.counts}}
        if pubs['main'][4]:
            checks['primary']['nonfinite_output'] = pubs['main'][4]
        secondary = None
        if secondary_enabled and '/gps/fix' in reader.topics:
            # the secondary level over what the primary node publishes + the GPS
            fix, vel = read_gps_messages(reader)
            ok = np.flatnonzero(np.all(np.isfinite(fix['lla']), axis=1) & (fix['status'] >= 0))
            sec_values = secondary_values(params_file, sec_overrides,
                                          fix['lla'][ok[0]] if ok.size else None)
            t_c, rate_c, accel_c, src, _ = pubs['main']
            if tight:
                main, result, sec_in, checks['secondary'] = run_closed_loop(
                    values, sec_values, released, dtheta, dv, msgs.log_ns[released.arrival],
                    pubs['main'], fix, vel, progress)
                runs['main'] = main
                pubs['main'] = primary_published(main.t_ns, main.dtheta_b, released)
            else:
                result, sec_in, checks['secondary'] = run_secondary(
                    sec_values, t_c, rate_c, accel_c, msgs.log_ns[released.arrival[src]], fix, vel)
            secondary = (sec_values, result, sec_in)
        with writer.open():
            if copy_inputs:
                copy_topics(reader, writer)
            write_primary(writer, main, pubs['main'], imu_topic=values['output_topic'],
                          drift_topic=values['drift_topic'], frame_id=frame_id,
                          compensation_topic=PRIMARY_COMPENSATION_TOPIC)
            for name, prefix in (('free_run', FREE_RUN_PREFIX), ('open_loop', OPEN_LOOP_PREFIX)):
                if name in runs:
                    write_primary(writer, runs[name], pubs[name], imu_topic=prefix + '/imu/corrected',
                                  drift_topic=prefix + '/drift', frame_id=frame_id)
            for key, value in reader.custom_data.items():
                writer.set_custom_data(key, value)
            events = processor_events(main.status,
                                      None if secondary is None else secondary[1][4])
            doc = {'primary': values, 'calibration_s': float(calibration_s), 'source_bag': str(bag),
                   'input_checks': checks, 'processors': events,
                   INPUTS_KEY: input_reference(reader, out, copy_inputs),
                   'primary_estimates': _jsonable(main.status)}
            if secondary is not None:
                origin = write_secondary(writer, secondary[0], secondary[1], secondary[2].t_ns,
                                         secondary[2].rate_b)
                doc['secondary'] = secondary[0]
                doc['nav_origin_lla'] = None if origin is None else origin.tolist()
                doc['nav_origin'] = (None if origin is None else
                                     {'lat_deg': float(np.degrees(origin[0])),
                                      'lon_deg': float(np.degrees(origin[1])),
                                      'alt_m': float(origin[2])})
                diag = dict(secondary[1][4])
                doc['alignment'] = alignment_record(diag.pop('alignment_log', []),
                                                    diag.get('alignment', {}))
                doc['secondary_estimates'] = _jsonable(diag)
            writer.set_custom_data(PROCESSING_KEY, json.dumps(doc, sort_keys=True))
    summary = {'samples': int(len(msgs.t_ns) + sum(msgs.counts.values())),
               'accepted': int(main.t_ns.size), 'rejected': int(main.n_rejected),
               'epochs': int(main.drift_t_ns.size), 'imu_rate': rate_text, 'input_checks': checks,
               'processors': events}
    if secondary is not None:
        summary['secondary'] = {'outputs': int(secondary[1][0].t_ns.size),
                                'epochs': int(len(secondary[1][1]['t_ns'])),
                                'counts': secondary[1][4]['counts']}
        summary['alignment'] = doc['alignment']
    summary['no_output'] = _silent_levels(summary, secondary, checks)
    return summary


def _silent_levels(summary: dict, secondary, checks: dict) -> list[str]:
    """Why each level that ran produced nothing (``process`` exits 4 when any did)."""
    from limu_damping.offline.outcome import primary_silence, secondary_silence
    out = []
    if summary['accepted'] == 0:
        out.append(primary_silence(summary['samples'], _level_counts('processors',
                                                                     summary['processors'])))
    if secondary is not None and summary['secondary']['outputs'] == 0:
        sec_in = secondary[2]
        span = (sec_in.t_ns[-1] - sec_in.t_ns[0]) * 1e-9 if len(sec_in) else None
        out.append(secondary_silence(secondary[1][4], span, secondary[0], checks.get('secondary')))
    return out


def check_output_against_input(bag, out) -> None:
    """Refuse an output that is the input, lies inside it or contains it (replacing it would
    destroy the input): :class:`~limu_damping.io.bag.topics.OutputRefusedError`."""
    b, o = Path(bag).resolve(), Path(out).resolve()
    if o == b or b in o.parents or o in b.parents:
        raise OutputRefusedError(f'output {out} is, contains or lies inside the input bag {bag}; '
                                 'choose another --out')


#: processor counters that count work done, not rejections or state changes
WORK_COUNTS = frozenset({'imu', 'epochs', 'samples', 'pos_updates', 'vel_updates'})


def processor_events(primary_status: dict, secondary_diagnostics: dict | None = None) -> dict:
    """What the processors themselves rejected and every state change, by name and level: the
    primary's rejections (``nonfinite``, ``out_of_range``, ``duplicate``, ``out_of_order``),
    ``resets``, ``gaps`` and replaced ``spikes``; the secondary's counters (dropped samples, gaps,
    resets, re-alignments, late GPS, ...) and its filter's (GPS outliers, re-acquisitions), without
    the :data:`WORK_COUNTS`. Zero counts are left out."""
    st = primary_status
    prim = {**st.get('rejected', {}), 'resets': st.get('resets', 0), 'gaps': st.get('gaps', 0),
            'spikes': int(np.sum(st.get('spikes', [0])))}
    out = {'primary': {k: int(v) for k, v in prim.items() if v}}
    if secondary_diagnostics is not None:
        d = secondary_diagnostics
        sec = {**d.get('counts', {}), **d.get('filter_counts', {})}
        out['secondary'] = {k: int(v) for k, v in sec.items() if v and k not in WORK_COUNTS}
    return out


def _jsonable(x):
    """``x`` with numpy arrays and scalars as lists and numbers, non-finite floats as None."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def alignment_record(log: list, final: dict) -> dict:
    """What ``process`` records of the secondary's alignments: ``first`` (kind, method, time,
    attitude and sigmas, residual of an in-motion fit, ...), ``realignments`` (each later start:
    after an IMU gap in motion or a reset), ``state`` (aligned or still aligning at the end) and
    ``restarts`` (windows restarted before the first alignment)."""
    log = _jsonable(list(log))
    return {'state': final.get('state', 'aligning'), 'first': log[0] if log else None,
            'realignments': log[1:], 'restarts': _jsonable(final.get('restarts', {})),
            'kind': final.get('kind')}


def alignment_line(record: dict | None) -> str:
    """One line for people: how and when the secondary aligned (``process`` prints it)."""
    first = (record or {}).get('first')
    if not first:
        return 'alignment: not aligned (no navigation output; see the processing metadata)'
    text = (f"alignment: {first.get('method', first.get('kind'))} at {first['t_s']:.1f} s, heading "
            f"{first['heading_deg']:.2f} +- {first['sigma_heading_deg']:.2f} deg, tilt sigma "
            f"{first['sigma_tilt_deg']:.3f} deg")
    if first.get('residual_rms_mps') is not None:
        text += f", fit residual {first['residual_rms_mps']:.3f} m/s"
    return text + f"; {len(record.get('realignments', []))} re-alignment(s)"


def _level_counts(title: str, levels: dict) -> str:
    parts = []
    for level, counts in levels.items():
        items = ', '.join(f'{k} {v}' for k, v in sorted(counts.items()) if v)
        parts.append(f'{level}: {items or "none"}')
    return f'{title}: ' + ('; '.join(parts) if parts else 'none')


def summary_line(summary: dict) -> str:
    """One line naming what the input checks and the processors rejected or flagged and the state
    changes (``process`` prints it on stderr):
    ``input checks: primary: ...; secondary: ... | processors: primary: ...; secondary: ...``."""
    line = _level_counts('input checks', summary.get('input_checks', {}))
    if 'processors' in summary:
        line += ' | ' + _level_counts('processors', summary['processors'])
    return line


# ------------------------------------------------------------------ secondary level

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
    (``robust_kind``, ``covariance_form`` and the IMU input checks exist in both: bare means primary;
    the GPS input checks are secondary only); a bare ``sensor_profile`` goes to both levels."""
    from limu_damping.params.secondary import SECONDARY_SPECS
    prim_names = {s.name for s in list(primary_params.PRIMARY_SPECS) + health_params.IMU_HEALTH_SPECS}
    sec_names = {s.name for s in list(SECONDARY_SPECS) + health_params.IMU_HEALTH_SPECS
                 + health_params.GPS_HEALTH_SPECS}
    prim, sec = {}, {}
    for name, value in dict(overrides or {}).items():
        if name.startswith('secondary.'):
            sec[name[len('secondary.'):]] = value
        elif name.startswith('primary.'):
            prim[name[len('primary.'):]] = value
        elif name == PROFILE_PARAM:
            prim[name] = sec[name] = value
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
    and the fallback without fixes), see
    :class:`~limu_damping.core.secondary.alignment_supervisor.AlignmentSupervisor`."""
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
    specs = [SENSOR_PROFILE_SPEC, *SECONDARY_SPECS, *health_params.IMU_HEALTH_SPECS,
             *health_params.GPS_HEALTH_SPECS]
    return load_params(specs, 'secondary_processing', 'secondary.yaml', params_file, over)


def run_secondary(values: dict[str, Any], t_ns, rate_b, accel_b, arrival_ns, fix: dict,
                  vel: dict | None):
    """:class:`SecondaryProcessor` over the corrected Imu as the secondary node receives it
    (``t_ns``, ``rate_b``, ``accel_b``; ``arrival_ns``: log time of the raw message behind each)
    and the GPS messages of :func:`read_gps_messages`, through the node's input path and GPS checks
    (:meth:`GpsInputCheck.check_stream`: arrival = log-time order). The accepted GPS messages go
    first (batch use, see the core's docstring), then the IMU in blocks.

    Returns ``((outputs, epochs, (lam_t, lam), innovations, diagnostics), released, counts)``:
    ``released`` the IMU samples the processor got
    (:class:`~limu_damping.core.input.path.Released`), ``counts`` the input checks' counts."""
    path, gps = secondary_input_path(values)
    rel = path.process(t_ns, rate_b, accel_b)
    path.finish()
    arrival = np.asarray(arrival_ns, np.int64)
    sec, gps_counts = secondary_with_gps(values, gps, rel.t_ns,
                                         arrival[rel.arrival] if len(rel) else arrival[:0], fix, vel)
    dtheta, dv = rel.increments()
    for a in range(0, len(rel), BLOCK):
        sec.add_imu(rel.t_ns[a:a + BLOCK], dtheta[a:a + BLOCK], dv[a:a + BLOCK])
    sec.flush()
    return secondary_result(sec), rel, {**path.counts, **gps_counts}


def secondary_with_gps(values: dict[str, Any], gps: GpsInputCheck, imu_t_ns, imu_arrival_ns,
                       fix: dict, vel: dict | None):
    """A :class:`SecondaryProcessor` for ``values`` with the GPS messages the node's GPS checks
    ``gps`` accept, given the IMU stamps the secondary accepts and their arrival (log) times
    (:meth:`GpsInputCheck.check_stream`), added first (batch use); returns ``(processor, counts)``."""
    from limu_damping.core.secondary.processor import SecondaryProcessor
    sec = SecondaryProcessor(secondary_config_of(values), record=True)
    res = gps.check_stream(imu_t_ns, imu_arrival_ns, fix, vel)
    ok = res['fix_ok']
    sec.add_gps_fix(fix['t_ns'][ok], fix['lla'][ok], res['fix_sigma'][ok], fix['status'][ok])
    if vel is not None and len(vel['t_ns']):
        vok = res['vel_ok']
        sec.add_gps_vel(vel['t_ns'][vok], vel['vel_n'][vok], res['vel_sigma'][vok])
    counts = dict(gps.counts)
    n_bad_fix = int(np.count_nonzero(~ok))
    if n_bad_fix:
        counts['gps_fix_rejected'] = n_bad_fix
    return sec, counts


def secondary_result(sec) -> tuple:
    """``(outputs, epochs, (lam_t, lam), innovations, diagnostics)`` of a flushed secondary."""
    diag = sec.diagnostics()
    diag['alignment_log'] = list(sec.alignment_log)
    return (sec.outputs(), sec.epoch_solutions(), sec.lambda_trace(), sec.innovations(), diag)


def run_closed_loop(values: dict[str, Any], sec_values: dict[str, Any], released, dtheta_b, dv_b,
                    log_ns, uncoupled_published: tuple, fix: dict, vel: dict | None,
                    progress: bool = False):
    """Both levels as one closed loop (:mod:`limu_damping.offline.tight_loop`) over the primary's
    released raw IMU (``log_ns``: each released sample's arrival log time); the GPS is checked on
    the secondary stamps of the uncoupled pass ``uncoupled_published`` (the
    :func:`primary_published` of the uncoupled main run). Returns ``(primary run, secondary
    result, samples the secondary received, secondary input counts)`` as :func:`run_primary` and
    :func:`run_secondary` give them."""
    from tqdm import tqdm

    from limu_damping.offline.tight_loop import BLOCK_S, run_tight
    t_c, rate_c, accel_c, src, _ = uncoupled_published
    pred_path, gps = secondary_input_path(sec_values)
    pred = pred_path.process(t_c, rate_c, accel_c)
    pred_path.finish()
    arrival = np.asarray(log_ns, np.int64)[src]
    sec, gps_counts = secondary_with_gps(sec_values, gps, pred.t_ns,
                                         arrival[pred.arrival] if len(pred) else arrival[:0], fix, vel)
    block = max(1, int(round(values['imu_rate_hz'] * BLOCK_S)))
    bar = tqdm(total=len(released), unit='sample', unit_scale=True, desc='closed loop',
               disable=not progress)
    loop_path, _ = secondary_input_path(sec_values)
    res = run_tight(primary_config_of(values), sec, loop_path, released, dtheta_b, dv_b, log_ns,
                    pred.t_ns, block, int(round(values['time_jump_back_s'] * 1e9)), progress=bar,
                    attitude_link=bool(values['attitude_from_secondary']))
    bar.close()
    return (primary_run_of(res.outputs, res.primary), secondary_result(sec), res.received,
            {**res.path_counts, **gps_counts})


def write_secondary(writer: BagWriter, values: dict[str, Any], result, imu_t_ns,
                    omega_b_in) -> np.ndarray | None:
    """Write the node's outputs (odometry ENU about the first solution, twist in body; fix; biases)
    and the evaluation topics; returns the odometry origin lla (None without outputs).
    ``imu_t_ns``, ``omega_b_in``: the stamps and rates (rad/s) of the IMU samples the secondary
    received (the odometry's body rate, as the node's ``_omega_at``)."""
    from rosbags.typesys import Stores, get_typestore
    from scipy.spatial.transform import Rotation

    from limu_damping.core.common.earth import lla_to_enu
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
        omega_b = _omega_at(np.asarray(imu_t_ns, np.int64), np.asarray(omega_b_in, float), t)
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


def _omega_at(t_in, omega_in, t_out) -> np.ndarray:
    """The secondary node's odometry body rate (``_omega_at``): the rate of the first received
    finite sample with stamp >= each output stamp, else the newest one. After a backwards stamp
    jump (the node clears its history) the replay below approximates when each output was
    published (the first received sample at or past its stamp)."""
    fin = np.isfinite(omega_in).all(axis=1)
    t_in, omega_in = t_in[fin], omega_in[fin]
    if t_in.size == 0:
        return np.zeros((len(t_out), 3))
    back = np.flatnonzero(np.diff(t_in) < 0)
    if back.size == 0:
        k = np.minimum(np.searchsorted(t_in, t_out, side='left'), t_in.size - 1)
        return omega_in[k]
    out = np.empty((len(t_out), 3))
    hist = []                                   # the node's deque, replayed in Python (rare)
    j = 0
    for i, t in enumerate(np.asarray(t_out).tolist()):
        while j < t_in.size and (not hist or t_in[j] <= t or hist[-1][0] < t):
            if hist and t_in[j] < hist[-1][0]:
                hist = []
            hist.append((int(t_in[j]), omega_in[j]))
            j += 1
        while len(hist) > 1 and hist[0][0] < t:
            hist.pop(0)
        out[i] = hist[0][1]
    return out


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
