"""Markdown table of the damping-mode comparison from a finished campaign.

    nice -n 10 limu-damping campaign bench/campaigns/damping_regimes.yaml --out out/damping_regimes \
        --workers 1
    .venv/bin/python bench/damping_regimes.py out/damping_regimes > bench/results/damping_regimes.md

Per cell and mode: mean over the seeds with the half-width of the 95 % Student-t interval of the
mean, for the horizontal RMS, the largest outage drift, the heading RMS and the ANEES; per cell and
metric the best fixed Lambda (full or a partial mode, lowest mean) and whether the adaptive mode's
mean lies within that mode's interval; and the adaptive mode's final Lambda per state group (mean
over its three states and the seeds, with the seeds' range).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from scipy import stats

METRICS = [('secondary.horizontal_rms_m', 'horizontal RMS, m', 2),
           ('secondary.max_outage_drift_m', 'outage drift, m', 2),
           ('secondary.attitude_rms_deg[2]', 'heading RMS, deg', 3),
           ('secondary.anees', 'ANEES', 1)]
GROUPS = ('pos', 'vel', 'att', 'accel_bias', 'gyro_bias', 'accel_scale', 'gyro_scale')
MODES = ('open_loop', 'full', 'partial_0.5', 'partial_0.9', 'partial_0.99', 'adaptive')
FIXED = ('full', 'partial_0.5', 'partial_0.9', 'partial_0.99')


def interval(v: np.ndarray) -> tuple[float, float]:
    """Mean and the half-width of its 95 % Student-t interval."""
    v = v[np.isfinite(v)]
    if v.size < 2:
        return float(np.mean(v)) if v.size else float('nan'), float('nan')
    return float(v.mean()), float(stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size))


def main(out_dir: str) -> int:
    table_all = pq.read_table(Path(out_dir) / 'results.parquet').to_pandas()
    table = table_all[table_all['status'] == 'ok']
    seeds = sorted(int(s) for s in table['seed'].unique())
    lines = [f'Seeds {seeds[0]}–{seeds[-1]} ({len(seeds)}); mean ± half-width of the 95 % interval of '
             'the mean over the seeds.', '']
    failed = int((table_all['status'] != 'ok').sum())
    if failed:
        lines += [f'{failed} run(s) failed and are left out.', '']
    for cell in table['cell'].unique():
        sub = table[table['cell'] == cell]
        lines += [f'### {cell}', '', '| mode | runs | ' + ' | '.join(m[1] for m in METRICS) + ' |',
                  '|---|---|' + '---|' * len(METRICS)]
        for mode in MODES:
            rows = sub[sub['mode'] == mode]
            if rows.empty:
                continue
            cells = []
            for key, _, nd in METRICS:
                m, h = interval(rows[key].to_numpy(float))
                cells.append(f'{m:.{nd}f} ± {h:.{nd}f}')
            lines.append(f'| {mode} | {len(rows)} | ' + ' | '.join(cells) + ' |')
        ad = sub[sub['mode'] == 'adaptive']
        verdicts = []
        for key, label, nd in METRICS:
            best = min((interval(sub[sub['mode'] == m][key].to_numpy(float)) + (m,) for m in FIXED
                        if not sub[sub['mode'] == m].empty), key=lambda t: t[0], default=None)
            if best is None or ad.empty:
                continue
            m_ad, _ = interval(ad[key].to_numpy(float))
            inside = abs(m_ad - best[0]) <= best[1]
            verdicts.append(f'{label}: best fixed {best[2]} {best[0]:.{nd}f} ± {best[1]:.{nd}f}, adaptive '
                            f'{m_ad:.{nd}f} ' + ('within' if inside else 'outside'))
        if verdicts:
            lines += ['', 'adaptive against the best fixed Λ: ' + '; '.join(verdicts) + '.']
        if not ad.empty:
            lam = np.array([[ad[f'secondary.lambda_final[{3 * g + k}]'].to_numpy(float) for k in range(3)]
                            for g in range(len(GROUPS))])          # (group, axis, seed)
            per_seed = lam.mean(axis=1)
            lines += ['', 'adaptive, final Λ per group (mean over axes and seeds; range over seeds): '
                      + ', '.join(f'{g} {per_seed[i].mean():.2f} [{per_seed[i].min():.2f}, '
                                  f'{per_seed[i].max():.2f}]' for i, g in enumerate(GROUPS))]
        lines.append('')
    print('\n'.join(lines))
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1]))
