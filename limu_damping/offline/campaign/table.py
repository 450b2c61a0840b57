"""The results table: one row per finished run of the plan, ``DIR/results.parquet`` (pyarrow) and
``DIR/results.csv``, each replaced atomically (written beside, then renamed) so a reader or an
interruption never sees half a table.

Columns, in order: ``key``, ``scenario``, the named axes (their labels), ``seed``, every parameter
the SPEC addresses (``level.NAME``, the run's resolved value; lists as JSON text), ``status``
(``ok``/``failed``), ``error`` (one line, failed runs), then the metrics as ``evaluate`` names them
(:func:`~limu_damping.offline.campaign.run.flatten_metrics`), in natural order. Rows follow the plan's
order, whatever order the runs finished in, so the table depends only on the SPEC and the code.
"""
from __future__ import annotations

import json
import os
import re
from pathlib import Path

__all__ = ['table_rows', 'column_order', 'write_table', 'read_table', 'PARQUET', 'CSV']

PARQUET = 'results.parquet'
CSV = 'results.csv'


def table_rows(plan, records: dict) -> list[dict]:
    """Rows of the runs of ``plan`` that have a record (``key -> ledger record``), in plan order."""
    rows = []
    for run in plan.runs:
        rec = records.get(run.key)
        if rec is None:
            continue
        row = {'key': run.key, **{c: run.labels.get(c) for c in plan.label_columns},
               'seed': run.seed}
        for name in plan.parameter_columns:
            v = run.columns[name]
            row[name] = json.dumps(v) if isinstance(v, (list, tuple)) else v
        row['status'] = rec['status']
        row['error'] = rec.get('error')
        row.update(rec.get('metrics') or {})
        rows.append(row)
    return rows


def column_order(plan, rows: list[dict]) -> list[str]:
    """Fixed and parameter columns first, then every metric any row has, in natural order."""
    head = ['key', *plan.label_columns, 'seed', *plan.parameter_columns, 'status', 'error']
    known = set(head)
    metrics = sorted({k for r in rows for k in r if k not in known}, key=_natural)
    return head + metrics


def _natural(name: str):
    return [(0, int(t), '') if t.isdigit() else (1, 0, t) for t in re.split(r'(\d+)', name)]


def to_arrow(plan, rows: list[dict]):
    """The rows as a :class:`pyarrow.Table` (types inferred per column; missing values null)."""
    import pyarrow as pa
    cols = column_order(plan, rows)
    arrays = {}
    for c in cols:
        values = [r.get(c) for r in rows]
        if all(v is None for v in values):
            arrays[c] = pa.array(values, type=pa.string() if c == 'error' else pa.null())
        else:
            arrays[c] = pa.array(values)
    return pa.table(arrays) if cols else pa.table({})


def write_table(plan, records: dict, out_dir: str | Path) -> int:
    """Write ``results.parquet`` and ``results.csv`` for the finished runs; returns the row count."""
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq
    out_dir = Path(out_dir)
    rows = table_rows(plan, records)
    table = to_arrow(plan, rows)
    _atomic(out_dir / PARQUET, lambda p: pq.write_table(table, p))
    _atomic(out_dir / CSV, lambda p: pacsv.write_csv(table, p))
    return len(rows)


def read_table(out_dir: str | Path):
    """``DIR/results.parquet`` as a :class:`pyarrow.Table`."""
    import pyarrow.parquet as pq
    return pq.read_table(Path(out_dir) / PARQUET)


def _atomic(path: Path, write) -> None:
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    try:
        write(str(tmp))
        with open(tmp, 'rb') as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
