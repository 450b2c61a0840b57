"""The campaign's summary page: ``DIR/summary.md`` and ``DIR/summary.html`` (one
:class:`~limu_damping.offline.report.Report`, so both say the same) with a box plot per cell
(``DIR/plots/cell_NNN.png``: one panel per summary metric, one box per mode).

A cell is one combination of the scenario and every grid axis except the grouping one (by default the
axis that sets ``secondary.damping_mode``); its runs differ only by seed. For each cell and group the
table gives the number of runs and, per metric, the mean over the seeds with the 95 % confidence
interval of that mean (Student t; n/a below two values). A metric a run could not compute (absent
from its row; the reason in ``runs.jsonl``) and any non-finite value are left out of the statistics.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ['write_summary', 'cell_statistics', 'mean_interval']

PLOTS = 'plots'


def mean_interval(values, level: float = 0.95) -> tuple[float, float, float, int]:
    """``(mean, low, high, n)`` of the finite ``values``: the Student-t interval of the mean."""
    from scipy.stats import t as student_t
    x = np.asarray([v for v in values if v is not None], float)
    x = x[np.isfinite(x)]
    n = int(x.size)
    if n == 0:
        return math.nan, math.nan, math.nan, 0
    mean = float(x.mean())
    if n < 2:
        return mean, math.nan, math.nan, n
    half = float(student_t.ppf(0.5 + level / 2.0, n - 1) * x.std(ddof=1) / math.sqrt(n))
    return mean, mean - half, mean + half, n


def _distinct(rows: list[dict]) -> list[dict]:
    """One row per run: a run two grid blocks share is one sample of its cell, not two."""
    seen, out = set(), []
    for row in rows:
        if row['key'] not in seen:
            seen.add(row['key'])
            out.append(row)
    return out


def _cell_key(plan, row) -> tuple:
    return tuple(row.get(c) for c in plan.cell_columns)


def cell_statistics(plan, rows: list[dict], metrics) -> list[dict]:
    """One entry per (cell, group) in order of first appearance: ``cell`` (column -> value),
    ``group``, ``runs``, ``failed`` and ``stats`` (metric -> (mean, low, high, n))."""
    groups: dict = {}
    for row in _distinct(rows):
        g = row.get(plan.group_by) if plan.group_by else None
        groups.setdefault((_cell_key(plan, row), g), []).append(row)
    out = []
    for (cell, g), members in groups.items():
        ok = [r for r in members if r['status'] == 'ok']
        out.append({'cell': dict(zip(plan.cell_columns, cell)), 'group': g, 'runs': len(members),
                    'failed': len(members) - len(ok),
                    'stats': {m: mean_interval([r.get(m) for r in ok]) for m in metrics}})
    return out


def _fmt(v) -> str:
    if v is None:
        return ''
    if isinstance(v, float):
        return 'n/a' if not math.isfinite(v) else f'{v:.4g}'
    return str(v)


def _fmt_stat(s) -> str:
    mean, lo, hi, n = s
    if n == 0:
        return 'n/a'
    if not math.isfinite(lo):
        return f'{mean:.4g}'
    return f'{mean:.4g} [{lo:.4g}, {hi:.4g}]'


def write_summary(plan, rows: list[dict], out_dir: str | Path) -> Path:
    """Write the page for the table ``rows`` (:func:`~.table.table_rows`); returns summary.md."""
    from limu_damping.offline.report import Report
    out_dir = Path(out_dir)
    present = {k for r in rows for k in r}
    metrics = [m for m in plan.summary_metrics if m in present]
    missing = [m for m in plan.summary_metrics if m not in present]
    n_failed = sum(1 for r in rows if r['status'] != 'ok')

    rep = Report(f'Campaign {plan.name}')
    if plan.description:
        rep.p(plan.description)
    rep.p(f'SPEC `{plan.source}`: {len(plan.runs)} runs planned, {len(rows)} finished '
          f'({n_failed} failed). Each run: simulate -> process -> evaluate; processing options '
          + ', '.join(f'{k} = {v}' for k, v in plan.process.items()) + '. Table: `results.parquet` '
          '/ `results.csv` (one row per run).')
    if missing:
        rep.p('Summary metrics not in the results (no finished run has them): '
              + ', '.join(f'`{m}`' for m in missing) + '.')
    group_name = plan.group_by or 'all runs'
    stats = cell_statistics(plan, rows, metrics)
    rep.h(1, 'Mean and 95 % interval of the mean, per cell' + (f' and {plan.group_by}'
                                                               if plan.group_by else ''))
    rep.p('Cells differ by the grid axes; the runs of a cell differ only by seed (a run two grid '
          'blocks share counts once). Each entry: mean over the finished runs [95 % Student-t '
          'interval of the mean]; n/a where no run has a finite value.')
    grouped = [group_name] if plan.group_by else []
    header = list(plan.cell_columns) + grouped + ['runs', 'failed'] + metrics
    table = []
    for s in stats:
        table.append([_fmt(s['cell'][c]) for c in plan.cell_columns]
                     + ([_fmt(s['group'])] if plan.group_by else [])
                     + [str(s['runs']), str(s['failed'])]
                     + [_fmt_stat(s['stats'][m]) for m in metrics])
    rep.table(header, table)

    if metrics and rows:
        rep.h(1, 'Box plots per cell')
        plots_dir = out_dir / PLOTS
        plots_dir.mkdir(exist_ok=True)
        cells: dict = {}
        for row in _distinct(rows):
            if row['status'] == 'ok':
                cells.setdefault(_cell_key(plan, row), []).append(row)
        for i, (cell, members) in enumerate(cells.items()):
            name = f'{PLOTS}/cell_{i:03d}.png'
            title = ', '.join(f'{c} = {_fmt(v)}' for c, v in zip(plan.cell_columns, cell))
            _box_plot(plan, members, metrics, title or plan.name, out_dir / name)
            rep.img(name, title or 'all runs',
                    f'one panel per metric, one box per {plan.group_by or "cell"} over the seeds (box: '
                    'quartiles, line: median, whiskers: 1.5 IQR, circles beyond).')

    failed = [r for r in rows if r['status'] != 'ok']
    if failed:
        rep.h(1, 'Failed runs')
        by_key = {r.key: r for r in plan.runs}
        rep.table(('key', 'run', 'error'),
                  [(r['key'], plan.describe(by_key[r['key']]), r['error'] or '') for r in failed])
    md = out_dir / 'summary.md'
    md.write_text(rep.to_markdown())
    (out_dir / 'summary.html').write_text(rep.to_html())
    return md


def _box_plot(plan, rows, metrics, title, path: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    groups = list(dict.fromkeys(r.get(plan.group_by) for r in rows)) if plan.group_by else [None]
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics) + 0.8, 3.6), squeeze=False)
    for ax, m in zip(axes[0], metrics):
        data, labels = [], []
        for g in groups:
            vals = np.asarray([r.get(m) for r in rows
                               if (plan.group_by is None or r.get(plan.group_by) == g)
                               and r.get(m) is not None], float)
            data.append(vals[np.isfinite(vals)])
            labels.append(_fmt(g) if g is not None else 'all')
        ax.boxplot(data, **{'tick_labels' if _has_tick_labels() else 'labels': labels})
        ax.set_title(m, fontsize=8)
        ax.tick_params(axis='x', labelrotation=30, labelsize=7)
        ax.tick_params(axis='y', labelsize=7)
        ax.grid(True, axis='y', alpha=0.3)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _has_tick_labels() -> bool:
    """Matplotlib >= 3.9 names boxplot's labels ``tick_labels`` (Ubuntu 24.04 ships 3.6)."""
    import matplotlib
    major, minor = (int(x) for x in matplotlib.__version__.split('.')[:2])
    return (major, minor) >= (3, 9)
