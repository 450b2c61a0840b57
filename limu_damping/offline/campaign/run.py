"""One campaign run, on a worker: simulate -> process -> evaluate, as the three commands do.

:func:`execute_run` takes a plain-dict task (picklable, built by :func:`task_for`) and returns a plain
dict; it never raises for a failed run -- the error goes into the record and the campaign goes on.
The bags live in a temporary folder removed afterwards, or under ``bags_dir/<key>`` when kept. Nothing
here starts ROS: the offline tools use rosbags and the pure core, no rclpy.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import socket
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

__all__ = ['task_for', 'execute_run', 'flatten_metrics', 'one_line', 'worker_probe']

#: What an error message shows instead of the run's (temporary) folder.
RUN_FOLDER = '<run folder>'


def task_for(run, process: dict, bags_dir: str | None = None) -> dict:
    """The worker's input for ``run`` (:class:`~limu_damping.offline.campaign.spec.Run`)."""
    return {'key': run.key, 'simulator': dict(run.simulator),
            'process_overrides': dict(run.process_overrides), 'process': dict(process),
            'bags_dir': bags_dir}


def execute_run(task: dict) -> dict:
    """Simulate, process and evaluate one run; returns its ledger record.

    ``{'key', 'status': 'ok' | 'failed', 'error': one line or None, 'metrics': flat dict,
    'not_available': metric -> reason, 'traceback', 'elapsed_s', 'cpu_s', 'host'}``; the error
    names the run's folder :data:`RUN_FOLDER`.
    """
    t0, cpu0 = time.perf_counter(), time.process_time()
    record: dict[str, Any] = {'key': task['key'], 'status': 'ok', 'error': None, 'metrics': {}}
    folder = None
    try:
        with _run_folder(task) as folder:
            metrics = _simulate_process_evaluate(task, folder)
            record['metrics'] = flatten_metrics(metrics)
            record['not_available'] = metrics.get('not_available') or {}
    except Exception as exc:  # noqa: BLE001 - a failed run is a result; the campaign goes on
        error = one_line(exc)
        if folder is not None:          # the table must not depend on where the bags were
            error = error.replace(str(folder), RUN_FOLDER)
        record.update(status='failed', error=error, traceback=traceback.format_exc())
    record['elapsed_s'] = time.perf_counter() - t0
    record['cpu_s'] = time.process_time() - cpu0
    record['host'] = f'{socket.gethostname()}:{os.getpid()}'
    return record


def _simulate_process_evaluate(task: dict, folder: Path) -> dict:
    from limu_damping.offline.evaluate import dump_metrics, evaluate_run
    from limu_damping.offline.process import process_bag
    from limu_damping.offline.simulate import write_bag

    simulated, processed = folder / 'simulated', folder / 'processed'
    opts = task['process']
    write_bag(task['simulator'], simulated, overwrite=True, progress=False)
    process_bag(simulated, processed, overrides=task['process_overrides'],
                calibration_s=opts['calibration_s'], overwrite=True, variants=opts['variants'],
                progress=False, secondary_enabled=opts['secondary'])
    metrics = evaluate_run(processed)
    if task.get('bags_dir'):
        dump_metrics(metrics, folder / 'metrics.json')
    return metrics


@contextlib.contextmanager
def _run_folder(task: dict):
    """``bags_dir/<key>`` (emptied first: a re-run after an interruption) or a temporary folder."""
    if task.get('bags_dir'):
        folder = Path(task['bags_dir']) / task['key']
        if folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
        yield folder
        return
    with tempfile.TemporaryDirectory(prefix=f'limu_campaign_{task["key"]}_') as tmp:
        yield Path(tmp)


def flatten_metrics(metrics: dict) -> dict:
    """``evaluate``'s metrics as flat columns: scalars keep their names; list elements become
    ``name[i]`` and dict entries ``name[key]`` (nested as deep as they go). The entries that are not
    figures (:data:`limu_damping.offline.evaluate.NOT_METRICS`: the bag's path, the reference, the
    fault events, the reasons of the metrics not available) are left out."""
    from limu_damping.offline.evaluate import NOT_METRICS
    out: dict[str, Any] = {}

    def put(name, v):
        if isinstance(v, dict):
            for k, x in v.items():
                put(f'{name}[{k}]', x)
        elif isinstance(v, (list, tuple)):
            for i, x in enumerate(v):
                put(f'{name}[{i}]', x)
        elif hasattr(v, 'item') and not isinstance(v, (str, bytes)):
            out[name] = v.item()                      # numpy scalar
        else:
            out[name] = v
    for name, v in metrics.items():
        if name not in NOT_METRICS:
            put(name, v)
    return out


def one_line(exc: BaseException) -> str:
    """``Type: message`` on one line."""
    text = ' '.join(str(exc).split())
    return f'{type(exc).__name__}: {text}' if text else type(exc).__name__


def worker_probe() -> str:
    """What a worker runs before the campaign: the offline tools import (the package is there)."""
    import limu_damping.offline.evaluate  # noqa: F401
    import limu_damping.offline.process  # noqa: F401
    import limu_damping.offline.simulate  # noqa: F401
    return str(Path(__file__).resolve().parents[2])
