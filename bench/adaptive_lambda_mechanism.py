"""What drives the adaptive Lambda (eqs 8-11) on the drives of the regime study: a Markdown report.

    nice -n 10 .venv/bin/python bench/adaptive_lambda_mechanism.py --seeds 201 202 203 \
        > bench/results/adaptive_lambda_mechanism.md

Runs the cells of ``bench/campaigns/damping_regimes.yaml`` (simulate -> process -> evaluate, as a
campaign run does, in this process) for the modes full, partial 0.5, partial 0.9 and adaptive, with
the damping of the secondary recorded epoch by epoch: the regressor ``X = x_{i-1/i-1}``, the update
increment ``eta = x_{i/i} - x_{i/i-1}`` (eq 7's residual at the Lambda in use), its predicted
variance ``W = P- - P+`` and Lambda. Per navigation state (and per sensor group), over the epochs
with a fix before the outage, split into the rest (before the vehicle moves) and the driving:

* how much the adaptive Lambda moved in each part, and where it stood at the outage start;
* the score of eq 11 at each fixed Lambda, ``z = sum(X eta / W) / sqrt(sum(X^2 / W))`` over the
  epochs eq 11 would use (N(0, 1) when eta is unpredictable from X; its sign is the way eq 11
  moves Lambda), mean and standard error over the seeds. In full mode ``X = eta_{i-1}``: z is then
  the lag-1 autocorrelation of the increments as eq 11 weighs it (white increments: 0; an
  under-reacting filter's keep their sign: > 0);

and the outage drift and horizontal RMS per mode (docs/algorithms.md, Adaptive Λ, reads them).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

from limu_damping.core.secondary import processor as processor_module
from limu_damping.core.secondary.damping import Damping
from limu_damping.offline.campaign.run import _simulate_process_evaluate, flatten_metrics, task_for
from limu_damping.offline.campaign.spec import plan_from_doc

SPEC = Path(__file__).resolve().parent / 'campaigns' / 'damping_regimes.yaml'
MODES = ('full', 'partial_0.5', 'partial_0.9', 'adaptive')
FIXED_LAMBDA = {'full': 0.0, 'partial_0.5': 0.5, 'partial_0.9': 0.9}
#: rows: every navigation state (ENU axes; att = tilt about east, north, and yaw), the sensor groups
ROWS = {**{f'{g} {a}': [3 * k + i] for k, g in enumerate(('pos', 'vel', 'att'))
           for i, a in enumerate(('E', 'N', 'U'))},
        'accel_bias': list(range(9, 12)), 'gyro_bias': list(range(12, 15))}


class RecordingDamping(Damping):
    """Damping that keeps, per adaptable epoch, what eqs 10-11 see (behaviour unchanged)."""

    instances: list = []

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.log = {k: [] for k in ('X', 'eta', 'W', 'lam', 'flagged')}
        self._x_prior = None
        RecordingDamping.instances.append(self)

    def propagate(self, x, Phi, T, P_prior_diag=None):
        x_prior, u = super().propagate(x, Phi, T, P_prior_diag)
        self._x_prior = x_prior[:self.n].copy()
        return x_prior, u

    def adapt(self, x_post, P_post_diag, flagged):
        super().adapt(x_post, P_post_diag, flagged)
        x_post = np.asarray(x_post, float)[:self.n]
        self.log['X'].append(self._x_prev.copy())
        self.log['eta'].append(x_post - self._x_prior)
        self.log['W'].append(self._p_prior - np.asarray(P_post_diag, float)[:self.n])
        self.log['lam'].append(self.current_lambda())
        self.log['flagged'].append(bool(flagged))


def run(spec: dict, cell: str, mode: str, seed: int) -> tuple[dict, dict]:
    doc = dict(spec, seeds={'first': seed, 'count': 1},
               grid={'cell': {cell: spec['grid']['cell'][cell]},
                     'mode': {mode: spec['grid']['mode'][mode]}})
    plan = plan_from_doc(doc)
    RecordingDamping.instances = []
    processor_module.Damping = RecordingDamping
    try:
        with tempfile.TemporaryDirectory(prefix='limu_mechanism_') as tmp:
            metrics = flatten_metrics(_simulate_process_evaluate(task_for(plan.runs[0], plan.process),
                                                                 Path(tmp)))
    finally:
        processor_module.Damping = Damping
    main = [d for d in RecordingDamping.instances if d.log['X']]
    if len(main) != 1:
        raise RuntimeError(f'expected one secondary damping with records, found {len(main)}')
    log = {k: np.asarray(v) for k, v in main[0].log.items()}
    metrics['lambda0'] = main[0].lambda0.copy()
    return metrics, log


def scores(log: dict, skip_ratio: float = 1.0) -> np.ndarray:
    """Per state, z of eq 11 over the epochs it would adapt in (informative, |X| >= sqrt W, not
    flagged)."""
    X, eta, W = log['X'], log['eta'], log['W']
    use = (W > 0) & (np.abs(X) >= skip_ratio * np.sqrt(np.abs(W))) & ~log['flagged'][:, None]
    Ws = np.where(use, W, 1.0)
    s = np.where(use, X * eta / Ws, 0.0).sum(axis=0)
    info = np.where(use, X * X / Ws, 0.0).sum(axis=0)
    return np.where(info > 0, s / np.sqrt(np.maximum(info, 1e-300)), np.nan)


def mean_se(v) -> str:
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    if v.size < 2:
        return f'{v.mean():+.2f}' if v.size else 'n/a'
    return f'{v.mean():+.2f} ± {v.std(ddof=1) / np.sqrt(v.size):.2f}'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seeds', type=int, nargs='+', required=True)
    ap.add_argument('--cells', nargs='+', default=['heading_20deg', 'baseline'])
    ap.add_argument('--spec', default=str(SPEC))
    a = ap.parse_args(argv)
    spec = yaml.safe_load(Path(a.spec).read_text())
    sim = spec['scenarios'][0]['set']
    outage_start, outage_len = sim['simulator.gps_outage_windows_s']
    # one fix per second: the epochs after the outage, and those of the driving before it
    n_after = int(round(sim['simulator.duration_s'] - outage_start - outage_len))
    n_drive = int(round(outage_start - sim['simulator.vehicle_initial_stationary_s']))
    out = sys.stdout
    out.write(f'# What drives the adaptive Λ (seeds {", ".join(map(str, a.seeds))})\n\n'
              f'`bench/adaptive_lambda_mechanism.py --seeds {" ".join(map(str, a.seeds))}` on the '
              f'cells of `{Path(a.spec).name}` ({sim["simulator.duration_s"]:.0f} s drives at rest '
              f'until {sim["simulator.vehicle_initial_stationary_s"]:.0f} s, GPS outage from '
              f'{outage_start:.0f} s for {outage_len:.0f} s). Epochs with a fix before the outage, '
              'split into "rest" and "driving". ΔΛ: how far the adaptive Λ moved in each part. '
              'z: the score of eq 11 at '
              'the Λ in use, `Σ X η / W / √(Σ X² / W)` per state over the epochs before the outage '
              '(N(0, 1) when η is unpredictable from X; its sign is the way eq 11 moves Λ; in full '
              'mode X is the previous increment and z their lag-1 autocorrelation). Means '
              '(± standard error) over the seeds (and the axes of a sensor group).\n')
    for cell in a.cells:
        res = {m: [run(spec, cell, m, s) for s in a.seeds] for m in MODES}
        out.write(f'\n## {cell}\n\n| mode | outage drift, m | horizontal RMS, m |\n|---|---|---|\n')
        for m in MODES:
            d = [r[0]['secondary.max_outage_drift_m'] for r in res[m]]
            h = [r[0]['secondary.horizontal_rms_m'] for r in res[m]]
            out.write(f'| {m} | {" / ".join(f"{v:.2f}" for v in d)} (mean {np.mean(d):.2f}) | '
                      f'{" / ".join(f"{v:.2f}" for v in h)} (mean {np.mean(h):.2f}) |\n')
        out.write('\n| state | Λ start | ΔΛ rest | ΔΛ driving | Λ at the outage start [range] | '
                  + ' | '.join(f'z {m}' for m in MODES) + ' |\n|' + '---|' * (5 + len(MODES)) + '\n')
        for row, js in ROWS.items():
            lam_start, d_rest, d_drive, lam_out = [], [], [], []
            for metrics, log in res['adaptive']:
                end = len(log['X']) - n_after
                lam, lam0 = log['lam'][:, js], metrics['lambda0'][js]
                lam_start.append(lam0.mean())
                d_rest.append(np.mean(lam[end - n_drive - 1] - lam0))
                d_drive.append(np.mean(lam[end - 1] - lam[end - n_drive - 1]))
                lam_out.append(np.mean(lam[end - 1]))
            zs = []
            for m in MODES:
                z = []
                for _, log in res[m]:
                    end = len(log['X']) - n_after
                    z.extend(scores({k: v[:end] for k, v in log.items()})[js])
                zs.append(mean_se(z))
            lam_out = np.array(lam_out)
            out.write(f'| {row} | {np.mean(lam_start):.2f} | {mean_se(d_rest)} | {mean_se(d_drive)} | '
                      f'{lam_out.mean():.2f} [{lam_out.min():.2f}, {lam_out.max():.2f}] | '
                      f'{" | ".join(zs)} |\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
