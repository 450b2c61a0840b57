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
                progress: bool = True) -> dict:
    """Primary processing of ``bag`` into a new bag ``out`` (input topics + outputs); returns a summary.

    Besides the node's outputs it writes, for evaluation, the free-run variant (the invariant used
    only during the first ``calibration_s``) under :data:`FREE_RUN_PREFIX` and the open-loop variant
    (K_omega = 0) under :data:`OPEN_LOOP_PREFIX`, and the parameters used in metadata.yaml
    custom_data (:data:`PROCESSING_KEY`).
    """
    from tqdm import tqdm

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
            writer.set_custom_data(PROCESSING_KEY, json.dumps(doc, sort_keys=True))
    return {'samples': int(len(imu.t_ns)), 'accepted': int(main.t_ns.size),
            'rejected': int(main.n_rejected), 'epochs': int(main.drift_t_ns.size)}
