"""Where the runs execute: a Dask cluster (a LocalCluster of one single-threaded worker process per
core, or an existing scheduler) or, for debugging, this process one run after another.

Both yield one ledger record per task as the runs finish, in any order. A run's numbers do not
depend on where it ran (one thread per worker; the seed fixes every random draw), so the table is
the same on 1 or N workers.
"""
from __future__ import annotations

import contextlib
import logging
import os
import signal
from concurrent.futures import CancelledError
from typing import Iterable, Iterator

from limu_damping.offline.campaign.run import execute_run, one_line

__all__ = ['CampaignError', 'SerialExecutor', 'DaskExecutor', 'default_workers']

#: How long to wait for an existing scheduler to answer and to have a worker, s.
CONNECT_TIMEOUT_S = 10.0
WORKER_WAIT_S = 30.0


class CampaignError(RuntimeError):
    """The campaign cannot go on (unreachable scheduler, workers without the package, lost cluster)."""


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:                       # not Linux
        return max(1, os.cpu_count() or 1)


@contextlib.contextmanager
def _workers_ignore_sigint():
    """Start worker processes with SIGINT ignored (inherited through exec; Python then installs no
    KeyboardInterrupt handler): a Ctrl-C at the terminal reaches the whole process group, and the
    campaign stops through the client, which writes the table and closes the cluster, instead of
    every worker dying with a traceback."""
    try:
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:                           # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class SerialExecutor:
    """Every run in this process, in order (no Dask; ``--serial``)."""

    workers = 1
    where = 'this process (serial)'

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def results(self, tasks: Iterable[dict]) -> Iterator[dict]:
        for task in tasks:
            yield execute_run(task)


class DaskExecutor:
    """Runs as Dask futures, one per task, prioritised in the order given.

    ``scheduler``: the address of an existing cluster (``tcp://HOST:PORT``; the package installed on
    its workers), else a LocalCluster of ``workers`` processes with one thread each.
    """

    def __init__(self, workers: int | None = None, scheduler: str | None = None):
        self.n_workers = workers or default_workers()
        self.scheduler = scheduler
        self.client = self.cluster = None
        self.workers = 0
        self.where = ''

    def __enter__(self):
        from dask.distributed import Client, LocalCluster
        if self.scheduler:
            try:
                self.client = Client(self.scheduler, timeout=f'{CONNECT_TIMEOUT_S:g}s')
            except (OSError, TimeoutError, ValueError) as exc:
                raise CampaignError(f'cannot reach the Dask scheduler at {self.scheduler}: '
                                    f'{one_line(exc)}') from None
            try:
                self.client.wait_for_workers(1, timeout=WORKER_WAIT_S)
            except (OSError, TimeoutError) as exc:
                self.client.close()
                raise CampaignError(f'the Dask scheduler at {self.scheduler} has no workers '
                                    f'(waited {WORKER_WAIT_S:g} s): {one_line(exc)}') from None
            self.workers = len(self.client.scheduler_info()['workers'])
            self.where = f'{self.workers} worker(s) of {self.scheduler}'
        else:
            # One thread per worker: the runs are single-threaded numpy/numba and must not share
            # a process (numba's and numpy's state, memory).
            with _workers_ignore_sigint():
                self.cluster = LocalCluster(n_workers=self.n_workers, threads_per_worker=1,
                                            processes=True, dashboard_address=None,
                                            silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
            self.workers = self.n_workers
            self.where = f'{self.n_workers} local worker process(es)'
        self._check_workers()
        return self

    def _check_workers(self) -> None:
        """Every worker imports the offline tools (the package is installed there), all at once
        before the first run."""
        from limu_damping.offline.campaign.run import worker_probe
        try:
            self.client.run(worker_probe)
        except Exception as exc:  # noqa: BLE001 - whatever the worker raised, in one line
            self.__exit__(None, None, None)
            raise CampaignError(f'a Dask worker cannot run limu_damping campaigns (is the package '
                                f'installed there?): {one_line(exc)}') from None

    def __exit__(self, *exc):
        try:
            if self.client is not None:
                self.client.close(timeout=10)
        finally:
            if self.cluster is not None:
                self.cluster.close(timeout=10)
        return False

    def results(self, tasks: Iterable[dict]) -> Iterator[dict]:
        from dask.distributed import as_completed
        from distributed.comm.core import CommClosedError
        tasks = list(tasks)
        futures = {}
        for i, task in enumerate(tasks):
            fut = self.client.submit(execute_run, task, key=f'limu-campaign-{task["key"]}',
                                     pure=False, priority=len(tasks) - i)
            futures[fut] = task['key']
        try:
            for fut in as_completed(list(futures)):
                try:
                    record = fut.result()
                except (CancelledError, CommClosedError) as exc:
                    raise CampaignError(f'lost the Dask cluster: {one_line(exc)}') from None
                except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: the run's failure
                    record = {'key': futures[fut], 'status': 'failed', 'error': one_line(exc),
                              'metrics': {}}
                fut.release()
                yield record
        finally:
            pending = [f for f in futures if not f.done()]
            if pending:
                self.client.cancel(pending)
