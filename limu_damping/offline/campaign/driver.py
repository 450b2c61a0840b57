"""The campaign loop: plan -> the runs not yet in the ledger -> executor -> ledger, table, summary.

Finished runs are appended to the ledger as they arrive and the table is rewritten (at most every
:data:`TABLE_EVERY_S`, and on the way out, Ctrl-C included, from the ledger as written), so an
interrupted campaign leaves a table of exactly the runs the ledger holds, and the same command
resumes it. SIGINT and SIGTERM both end it this way (exit code 130), whatever signal dispositions
the process inherited.
"""
from __future__ import annotations

import contextlib
import json
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from limu_damping.offline.campaign.ledger import Ledger
from limu_damping.offline.campaign.run import task_for
from limu_damping.offline.campaign.table import CSV, PARQUET, table_rows, write_table

__all__ = ['Outcome', 'run_campaign', 'LEDGER', 'PLAN']

LEDGER = 'runs.jsonl'
PLAN = 'plan.json'
BAGS = 'bags'
TABLE_EVERY_S = 2.0
#: Signals that end a campaign as interrupted (exit code 130), the table written.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@dataclass
class Outcome:
    """What one invocation did."""

    planned: int            # rows of the plan
    distinct: int           # distinct runs (keys)
    resumed: int            # distinct runs finished by an earlier invocation
    ran: int                # distinct runs finished now
    failed: int             # failed rows in the table
    rows: int               # rows in the table
    interrupted: bool = False


def run_campaign(plan, out_dir: str | Path, executor, *, keep_bags: bool = False,
                 retry_failed: bool = False, progress: bool = True, summary: bool = True,
                 log=None) -> Outcome:
    """Run the ``plan``'s unfinished runs and write ``out_dir``.

    ``executor``: a :class:`~limu_damping.offline.campaign.executor.DaskExecutor` or
    ``SerialExecutor`` (entered here), or a callable returning one, called only when there is work
    (no cluster is started to find that everything is done)."""
    from tqdm import tqdm
    log = log or (lambda msg: print(msg, file=sys.stderr))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_plan(plan, out_dir)
    ledger = Ledger(out_dir / LEDGER)
    records = ledger.load()
    planned_keys = {r.key for r in plan.runs}
    done = {k for k, r in records.items()
            if k in planned_keys and (r.get('status') == 'ok' or not retry_failed)}
    distinct = plan.unique_runs()
    # Seed-major: every cell's first seed before any cell's second, so a partial table is balanced.
    seed_rank = {s: i for i, s in enumerate(dict.fromkeys(r.seed for r in plan.runs))}
    pending = sorted((r for r in distinct if r.key not in done),
                     key=lambda r: (seed_rank[r.seed], r.index))
    bags_dir = str(out_dir.resolve() / BAGS) if keep_bags else None
    outcome = Outcome(planned=len(plan.runs), distinct=len(distinct), resumed=len(done), ran=0,
                      failed=0, rows=0)
    head = (f'campaign {plan.name}: {len(plan.runs)} runs ({len(distinct)} distinct), '
            f'{len(done)} finished earlier, {len(pending)} to run')
    last_write = time.monotonic()
    with _interrupt_on_signals():
        try:
            if not pending:
                log(head)
            else:
                ex = executor() if callable(executor) else executor
                with ex:
                    log(f'{head} on {ex.where}')
                    bar = tqdm(total=len(pending), unit='run', desc=plan.name, disable=not progress,
                               file=sys.stderr, dynamic_ncols=True)
                    failed_now = 0
                    try:
                        for record in ex.results(task_for(r, plan.process, bags_dir) for r in pending):
                            ledger.append(record)
                            records[record['key']] = record
                            outcome.ran += 1
                            if record['status'] != 'ok':
                                failed_now += 1
                                bar.set_postfix(failed=failed_now)
                                log(f'campaign {plan.name}: run {record["key"]} failed: '
                                    f'{record["error"]}')
                            bar.update(1)
                            if time.monotonic() - last_write >= TABLE_EVERY_S:
                                write_table(plan, records, out_dir)
                                last_write = time.monotonic()
                    finally:
                        bar.close()
        except KeyboardInterrupt:
            outcome.interrupted = True
            raise
        finally:
            # From the ledger itself: a Ctrl-C may fall between a record's append and its entry above.
            records = ledger.load()
            outcome.rows = write_table(plan, records, out_dir)
            rows = table_rows(plan, records)
            outcome.failed = sum(1 for r in rows if r['status'] != 'ok')
            if outcome.interrupted:
                log(f'campaign {plan.name}: interrupted; {outcome.rows} of {len(plan.runs)} rows '
                    f'finished are in {out_dir / PARQUET}; run the same command to resume')
    if summary:
        from limu_damping.offline.campaign.summary import write_summary
        write_summary(plan, rows, out_dir)
    log(f'campaign {plan.name}: {outcome.rows} of {len(plan.runs)} rows finished, '
        f'{outcome.failed} failed; {out_dir / PARQUET}, {out_dir / CSV}'
        + (f', {out_dir / "summary.md"}' if summary else ''))
    return outcome


def _raise_interrupt(signum, frame):
    # Repeats (a double Ctrl-C) are ignored from here on: they must not cut the table's write short.
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    raise KeyboardInterrupt(signal.Signals(signum).name)


@contextlib.contextmanager
def _interrupt_on_signals():
    """SIGINT and SIGTERM raise KeyboardInterrupt once while the campaign runs, also when this
    process was started with SIGINT ignored (a background job of a shell script inherits that) or
    is ended by a batch system's SIGTERM: the table is then written from the ledger as for a
    Ctrl-C, and the caller's handlers come back after it."""
    previous = {}
    try:
        for sig in STOP_SIGNALS:
            previous[sig] = signal.signal(sig, _raise_interrupt)
    except ValueError:               # not the main thread: signals stay the caller's business
        pass
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _write_plan(plan, out_dir: Path) -> None:
    """``DIR/plan.json``: every planned run with its key, labels, seed and parameter settings."""
    doc = {'name': plan.name, 'description': plan.description, 'source': plan.source,
           'process': plan.process,
           'runs': [{'key': r.key, 'labels': r.labels, 'seed': r.seed, 'columns': r.columns,
                     'process_overrides': r.process_overrides} for r in plan.runs]}
    tmp = out_dir / f'.{PLAN}.tmp'
    tmp.write_text(json.dumps(doc, indent=1, sort_keys=True))
    tmp.replace(out_dir / PLAN)
