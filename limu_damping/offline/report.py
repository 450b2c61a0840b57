"""One-page evaluation report of a processed run: Markdown (and a self-contained HTML) with the PNGs.

``limu-damping report DIR --out REPORT_DIR`` calls :func:`write_report`. ``DIR`` is always a processed
bag (the output of ``limu-damping process``): its metadata.yaml ``custom_data`` gives the run's
description (:data:`~limu_damping.offline.process.SIMULATOR_KEY`,
:data:`~limu_damping.offline.process.PROCESSING_KEY`).
The metrics and plots are either computed here (:func:`limu_damping.offline.evaluate.evaluate_run` with the
plots written straight into ``REPORT_DIR``) or, to avoid evaluating twice, taken from an earlier
``limu-damping evaluate`` (``--metrics FILE --plots DIR``: the PNGs are copied next to the page).

The page holds: the run's description and the parameters that matter, a targets table (the figures
with a target, with pass/fail), a table of every metric with its unit, and every
figure with a one-line "how to read this". Rendering is from one list of blocks (:class:`Report`), so
the Markdown and the HTML say the same thing.
"""
from __future__ import annotations

import html
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import chi2

from limu_damping.io.atomic import check_output_folder, output_dir
from limu_damping.io.bag import OutputRefusedError
from limu_damping.offline.evaluate import NOT_METRICS

__all__ = ['write_report', 'build_report', 'targets', 'anees_band', 'metric_rows', 'Report',
           'FIGURES', 'METRIC_INFO']

#: Per-axis / per-state labels of list-valued metrics.
AXES = ('x', 'y', 'z')
RPH = ('roll', 'pitch', 'heading')
ENU = ('E', 'N', 'U')

#: name -> (meaning, unit). Names not listed get their unit from the suffix (:func:`unit_of`).
METRIC_INFO: dict[str, tuple[str, str]] = {
    'faults.flagged': ('stretches of /diagnostics reports naming a fault or a non-OK state '
                       '(table "Faults flagged by the nodes")', '—'),
    'primary.angular_error_reduction': (
        'smallest over the axes of |raw final angular error| / |corrected final angular error|', '×'),
    'primary.angular_error_reduction_per_axis': ('the same ratio per axis (x, y, z)', '×'),
    'primary.final_angular_error_raw_arcsec': ('final angular error of the raw channel (x, y, z)',
                                               'arcsec'),
    'primary.final_angular_error_corrected_arcsec': (
        'final angular error of the smoothed + drift-compensated channel (x, y, z)', 'arcsec'),
    'primary.free_run_reduction': (
        'error reduction accumulated after the calibration window (invariant used only inside it)',
        '×'),
    'primary.free_run_reduction_per_axis': ('the free-run ratio per axis (x, y, z)', '×'),
    'primary.calibration_s': ('calibration window of the free-run variant', 's'),
    'primary.drift_error_deg_per_h': ('drift-estimate error against truth at each horizon (x, y, z)',
                                      'deg/h'),
    'primary.drift_error_over_bound': (
        'RMS over axes and horizons 600/3600 s of drift error / σ of the optimal filter', '—'),
    'primary.sigma_opt_deg_per_h': ('σ of the optimal drift filter (Cramér–Rao limit) per horizon',
                                    'deg/h'),
    'primary.allan_quantization_ratio': (
        'Allan deviation at τ = 1 sample, raw / smoothed (gyro z): quantization noise lowered', '×'),
    'primary.allan_arw_ratio': ('fitted angle random walk N, smoothed / raw (gyro z)', '—'),
    'primary.allan_arw_deg_per_sqrt_h': ('fitted angle random walk N (raw, smoothed)', 'deg/√h'),
    'primary.allan_quantization_arcsec': ('fitted quantization Q (raw, smoothed)', 'arcsec'),
    'secondary.horizontal_rms_m': ('horizontal position error RMS while GPS is available', 'm'),
    'secondary.vertical_rms_m': ('vertical position error RMS while GPS is available', 'm'),
    'secondary.velocity_rms_mps': ('velocity error RMS (norm) while GPS is available', 'm/s'),
    'secondary.velocity_rms_enu_mps': ('velocity error RMS per axis (E, N, U)', 'm/s'),
    'secondary.attitude_rms_deg': ('attitude error RMS (roll, pitch, heading)', 'deg'),
    'secondary.heading_rms_deg': ('heading error RMS while GPS is available', 'deg'),
    'secondary.outputs_outside_reference': (
        "navigation outputs left out: outside the reference's time span or inside a hole of it",
        'count'),
    'secondary.max_outage_drift_m': ('largest horizontal error reached inside a GPS outage', 'm'),
    'secondary.outages_s': ('GPS outages found in /gps/fix (gap lengths)', 's'),
    'secondary.outputs': ('navigation outputs evaluated', 'count'),
    'secondary.anees': ('time-averaged NEES of the 15-state error (15 when consistent)', '—'),
    'secondary.anees_plain_bias_truth': (
        'ANEES with the plain accelerometer-bias truth (scale factor/misalignment not folded in)',
        '—'),
    'secondary.anees_nav9': ('ANEES of the 9 navigation states against the reference (9 when '
                             'consistent)', '—'),
    'secondary.anees_blocks': ('ANEES per 3-state block (3 when consistent)', '—'),
    'secondary.epochs': ('filter epochs in the ANEES', 'count'),
    'secondary.gps_flagged': ('GPS position/velocity updates flagged as outliers by the robust update',
                              'count'),
    'secondary.lambda_final': ('damping coefficients Λ at the end of the run (15 or 21 states)', '—'),
}

_SUFFIX_UNITS = (('_deg_per_sqrt_h', 'deg/√h'), ('_deg_per_h', 'deg/h'), ('_arcsec', 'arcsec'),
                 ('_mps', 'm/s'), ('_deg', 'deg'), ('_m', 'm'), ('_s', 's'))


def unit_of(name: str) -> str:
    """Unit of a metric: from :data:`METRIC_INFO`, else from its name's suffix, else '—'."""
    if name in METRIC_INFO:
        return METRIC_INFO[name][1]
    for suffix, unit in _SUFFIX_UNITS:
        if name.endswith(suffix) or f'{suffix}_' in name:
            return unit
    return '—'


def _fmt(v: Any) -> str:
    """Short human form of a metric value (4 significant digits; lists of 3 labelled x, y, z)."""
    if v is None:
        return 'n/a'
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return 'n/a' if not np.isfinite(v) else f'{float(v):.4g}'
    if isinstance(v, (list, tuple)):
        return ', '.join(_fmt(x) for x in v) if v else '(none)'
    return str(v)


def _fmt_labelled(name: str, v: Any) -> str:
    if isinstance(v, (list, tuple)) and len(v) == 3 and all(isinstance(x, (int, float)) or x is None
                                                            for x in v):
        labels = RPH if 'attitude' in name else ENU if 'enu' in name else AXES
        if name.endswith(('allan_arw_deg_per_sqrt_h', 'allan_quantization_arcsec')):
            labels = AXES
        return ', '.join(f'{lab} {_fmt(x)}' for lab, x in zip(labels, v))
    if name == 'secondary.lambda_final' and isinstance(v, (list, tuple)) and len(v) in (15, 21):
        from limu_damping.offline.evaluate_secondary import LAMBDA_LABELS
        return ', '.join(f'{lab} {_fmt(x)}' for lab, x in zip(LAMBDA_LABELS, v))
    return _fmt(v)


def metric_rows(metrics: dict) -> list[tuple[str, str, str, str]]:
    """``(name, value, unit, meaning)`` for every metric; dict-valued metrics give one row per key
    (``name[key]``). The ``bag`` entry (a path, not a metric) is left to the description."""
    rows = []
    for name in sorted(metrics):
        if name in NOT_METRICS:                   # sections of their own on the page
            continue
        v = metrics[name]
        meaning, unit = METRIC_INFO.get(name, ('', unit_of(name)))
        if isinstance(v, dict):
            for k in v:
                rows.append((f'{name}[{k}]', _fmt_labelled(name, v[k]), unit, meaning))
        else:
            rows.append((name, _fmt_labelled(name, v), unit, meaning))
    return rows


def anees_band(epochs: int, dof: int = 15, p: float = 0.95) -> tuple[float, float]:
    """Two-sided ``p`` band of the time average of ``epochs`` independent chi-square(``dof``) values.

    The sum of K independent chi2(dof) is chi2(K dof), so the mean lies in
    ``chi2.ppf((1 -+ p) / 2, K dof) / K``. Consecutive epochs of a filter are correlated, which
    widens the true band: this one is the strict (narrow) reading.
    """
    k = max(int(epochs), 1)
    a = (1.0 - p) / 2.0
    return float(chi2.ppf(a, k * dof) / k), float(chi2.ppf(1.0 - a, k * dof) / k)


@dataclass
class Target:
    """One figure with a target: its value, the rule as text, and pass/fail (None = not judged)."""

    metric: str
    rule: str
    value: float | None
    passed: bool | None
    note: str = ''

    @property
    def verdict(self) -> str:
        if self.passed is not None:
            return 'PASS' if self.passed else 'FAIL'
        return 'not measured' if self.value is None else 'not judged'


#: The primary targets are set for the static bench test; a moving base (vehicle, turntable) rotates
#: the gyro axes, so Allan curves and raw drift accumulation there are not the paper's experiment.
PRIMARY_TARGET_SCENARIOS = ('static',)


def targets(metrics: dict, scenario: str | None = None) -> list[Target]:
    """The targets of the primary and the secondary level, judged on ``metrics``.

    ``scenario`` (the simulator's): primary targets are judged only on the static bench scenario (or
    when unknown); elsewhere the value is shown with verdict 'not judged'.
    """
    def val(name):
        v = metrics.get(name)
        return float(v) if isinstance(v, (int, float)) and np.isfinite(v) else None

    out = []
    primary_judged = scenario is None or scenario in PRIMARY_TARGET_SCENARIOS

    na = metrics.get('not_available') or {}

    def add(name, rule, test, note='', missing='not measured in this run', judged=True):
        v = val(name)
        if v is None:
            out.append(Target(name, rule, None, None, na.get(name, missing)))
        elif not judged:
            out.append(Target(name, rule, v, None,
                              f'target set for the static bench test, this run is {scenario}'))
        else:
            out.append(Target(name, rule, v, bool(test(v)), note))

    add('primary.angular_error_reduction', '≥ 10', lambda v: v >= 10.0,
        'paper claim: at least an order of magnitude on every axis',
        judged=primary_judged)
    add('primary.drift_error_over_bound', '≤ 1.5', lambda v: v <= 1.5,
        'the target is for 5 seeds of 1 h pooled; one run is indicative only',
        'needs a run of at least 600 s and the simulator parameters', judged=primary_judged)
    add('primary.allan_quantization_ratio', '≥ 10', lambda v: v >= 10.0,
        'quantization slope lowered about 10x or more', judged=primary_judged)
    add('primary.allan_arw_ratio', '0.9 … 1.1', lambda v: 0.9 <= v <= 1.1,
        'angle random walk unchanged within 10 %', 'needs a run long enough for τ ≥ 1 s fits',
        judged=primary_judged)
    epochs = metrics.get('secondary.epochs')
    if val('secondary.anees') is not None and epochs:
        lo, hi = anees_band(int(epochs))
        add('secondary.anees', f'{lo:.2f} … {hi:.2f}', lambda v: lo <= v <= hi,
            f'95 % band of the mean of {int(epochs)} independent χ²(15); correlated epochs widen '
            'it, and the target is for clean GPS data')
    else:
        why = na.get('secondary.anees',
                     na.get('secondary.*', 'no secondary level (or no epochs) in this run'))
        out.append(Target('secondary.anees', 'near 15 (95 % χ² band)', val('secondary.anees'), None,
                          why))
    return out


# ----------------------------------------------------------------------------- figures

@dataclass(frozen=True)
class Figure:
    """A PNG that ``evaluate`` may write, where it goes on the page and how to read it."""

    file: str
    section: str
    caption: str
    how_to_read: str


#: Every figure ``evaluate`` writes, in page order.
FIGURES: tuple[Figure, ...] = (
    Figure('fig4_raw_vs_smoothed.png', 'primary', 'Raw vs smoothed gyro output (paper Fig. 4)',
           'Top: the raw accumulated angle climbs in pulse steps (grey; with randomized readout it '
           'flickers between neighbouring pulse counts); the smoothed angle (black) should run '
           'through the steps without lag. Bottom: per-sample increments, '
           'quantized (grey) vs smoothed (black).'),
    Figure('fig5_true_drift.png', 'primary', 'True gyro drift and its estimate (paper Fig. 5)',
           'Solid: the simulated drift per axis; dashed: the primary estimate. Dashed should settle '
           'on solid within a few epochs and follow its slow wander.'),
    Figure('fig6_7_drift_error.png', 'primary',
           'Drift-estimate error with and without damping (paper Figs. 6 and 7)',
           'Error of the drift estimate per axis; the dashed lines are ±1σ of the optimal filter. '
           'A consistent, efficient estimate stays mostly inside them; left (damped) and right '
           '(open loop) should look alike if damping does not disturb the estimate.'),
    Figure('angular_error.png', 'primary', 'Gyro angular error: raw vs corrected channel',
           'Integrated output minus true rotation per axis. Raw grows linearly with the drift; the '
           'corrected channel should stay near zero (note the different vertical scales).'),
    Figure('allan.png', 'primary', 'Allan deviation of gyro z: raw vs smoothed',
           'At short τ the raw curve falls as 1/τ (quantization); the smoothed curve should sit far '
           'below it there and join the raw curve on the −1/2 slope (angle random walk) at long τ.'),
    Figure('secondary_position_error.png', 'secondary', 'Position error with ±3σ bounds',
           "Error of the navigation position (E, N, U) against truth; grey is the filter's own ±3σ. "
           'The error should stay inside the grey band, which widens during GPS outages. '
           'Red crosses: GPS fixes the robust update flagged as outliers (an offline-processed bag; a '
           'live recording has no innovation records).'),
    Figure('secondary_velocity_error.png', 'secondary', 'Velocity error with ±3σ bounds',
           'As above for velocity (E, N, U): inside the grey band when the filter is consistent.'),
    Figure('secondary_attitude_error.png', 'secondary', 'Attitude error with ±3σ bounds',
           'Roll, pitch, heading errors; heading is the weakly observable one and has the wider band.'),
    Figure('secondary_lambda.png', 'secondary', 'Damping coefficients Λ',
           'Λ is the share of each state estimate kept in the filter (not fed back) per filter '
           'period: 0 = full reset (every estimate fed back into the SINS, mode full), '
           'Φ_jj ≈ 1 = open loop. Constant lines for the full/partial modes; adaptive Λ moves with '
           'the innovations.'),
    Figure('secondary_nees.png', 'secondary', 'NEES of the 15-state error against truth',
           'Per-epoch normalised estimation error squared; its time average (ANEES) should be near '
           '15 (dashed). Consistently above: the filter is over-confident; below: too pessimistic.'),
)
_KNOWN = {f.file for f in FIGURES}


# ----------------------------------------------------------------------------- page model

@dataclass
class Report:
    """The page as a list of blocks: ('h', level, text), ('p', text), ('table', header, rows),
    ('img', file, caption, how_to_read), ('pre', summary, text)."""

    title: str
    blocks: list = field(default_factory=list)

    def h(self, level: int, text: str):
        self.blocks.append(('h', level, text))

    def p(self, text: str):
        self.blocks.append(('p', text))

    def table(self, header, rows):
        self.blocks.append(('table', tuple(header), [tuple(r) for r in rows]))

    def img(self, file: str, caption: str, how: str):
        self.blocks.append(('img', file, caption, how))

    def pre(self, summary: str, text: str):
        self.blocks.append(('pre', summary, text))

    def images(self) -> list[str]:
        return [b[1] for b in self.blocks if b[0] == 'img']

    def to_markdown(self) -> str:
        def cell(s):
            return str(s).replace('|', '\\|').replace('\n', ' ')
        lines = [f'# {self.title}', '']
        for b in self.blocks:
            if b[0] == 'h':
                lines += ['#' * (b[1] + 1) + ' ' + b[2], '']
            elif b[0] == 'p':
                lines += [b[1], '']
            elif b[0] == 'table':
                lines.append('| ' + ' | '.join(cell(c) for c in b[1]) + ' |')
                lines.append('|' + '---|' * len(b[1]))
                lines += ['| ' + ' | '.join(cell(c) for c in r) + ' |' for r in b[2]]
                lines.append('')
            elif b[0] == 'img':
                lines += [f'![{b[2]}]({b[1]})', '', f'*{b[2]}.* How to read this: {b[3]}', '']
            elif b[0] == 'pre':
                lines += [f'<details><summary>{b[1]}</summary>', '', '```', b[2], '```', '',
                          '</details>', '']
        return '\n'.join(lines)

    def to_html(self) -> str:
        e = html.escape
        out = ['<!DOCTYPE html>', '<html><head><meta charset="utf-8">', f'<title>{e(self.title)}</title>',
               '<style>body{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}'
               'table{border-collapse:collapse;font-size:90%}td,th{border:1px solid #bbb;'
               'padding:2px 6px;text-align:left}img{max-width:100%}.pass{color:#070}'
               '.fail{color:#b00;font-weight:bold}figcaption{font-size:90%;margin-bottom:1.5em}'
               '</style></head><body>', f'<h1>{e(self.title)}</h1>']
        for b in self.blocks:
            if b[0] == 'h':
                out.append(f'<h{b[1] + 1}>{e(b[2])}</h{b[1] + 1}>')
            elif b[0] == 'p':
                out.append('<p>' + re.sub(r'`([^`]+)`', r'<code>\1</code>', e(b[1])) + '</p>')
            elif b[0] == 'table':
                out.append('<table><tr>' + ''.join(f'<th>{e(c)}</th>' for c in b[1]) + '</tr>')
                for r in b[2]:
                    tds = []
                    for c in r:
                        cls = (' class="pass"' if str(c).startswith('PASS') else
                               ' class="fail"' if str(c).startswith('FAIL') else '')
                        tds.append(f'<td{cls}>{e(str(c))}</td>')
                    out.append('<tr>' + ''.join(tds) + '</tr>')
                out.append('</table>')
            elif b[0] == 'img':
                how = re.sub(r'`([^`]+)`', r'<code>\1</code>', e(b[3]))
                out.append(f'<figure><img src="{e(b[1])}" alt="{e(b[2])}"><figcaption><b>{e(b[2])}.'
                           f'</b> How to read this: {how}</figcaption></figure>')
            elif b[0] == 'pre':
                out.append(f'<details><summary>{e(b[1])}</summary><pre>{e(b[2])}</pre></details>')
        out.append('</body></html>')
        return '\n'.join(out) + '\n'


# ----------------------------------------------------------------------------- description

_SIM_KEYS = (('sensor_profile', ''), ('scenario', ''), ('duration_s', 's'), ('seed', ''),
             ('imu_rate_hz', 'Hz'),
             ('lat0_deg', 'deg'), ('lon0_deg', 'deg'), ('gyro_turn_on_drift_deg_per_h', 'deg/h'),
             ('gyro_gm_sigma_deg_per_h', 'deg/h'), ('gyro_gm_tau_s', 's'),
             ('gyro_arw_deg_per_sqrt_h', 'deg/√h'), ('gyro_pulse_weight_arcsec', 'arcsec'),
             ('gyro_random_readout', ''), ('accel_bias_ug', 'µg'), ('gps_enabled', ''),
             ('gps_rate_hz', 'Hz'), ('gps_pos_sigma_h_m', 'm'), ('gps_outlier_probability', ''),
             ('gps_outlier_magnitude_m', 'm'), ('gps_outage_windows_s', ''),
             ('gps_step_windows_s', ''))
_PRIMARY_KEYS = (('sensor_profile', ''), ('window_length', 'samples'), ('smoothing_bypass', ''),
                 ('degree_min', ''), ('degree_max', ''),
                 ('epoch_s', 's'), ('K_omega', ''), ('drift_model', ''), ('robust_kind', ''),
                 ('covariance_form', ''), ('attitude_source', ''))
_SECONDARY_KEYS = (('sensor_profile', ''), ('damping_mode', ''), ('robust_kind', ''),
                   ('covariance_form', ''),
                   ('filter_period_s', 's'), ('coupling', ''), ('alignment', ''),
                   ('use_gps_velocity', ''))


def _param_rows(values: dict, keys, where: str) -> list[tuple[str, str, str]]:
    rows = []
    for k, unit in keys:
        if k in values:
            v = values[k]
            if k == 'gyro_turn_on_drift_deg_per_h' and values.get('gyro_turn_on_drift_explicit'):
                k, v = 'gyro_turn_on_drift_b_deg_per_h', values.get('gyro_turn_on_drift_b_deg_per_h')
            if k.endswith('_windows_s') and isinstance(v, (list, tuple)):
                pairs = [(a, d) for a, d in zip(v[0::2], v[1::2]) if d > 0]
                text = ', '.join(f'{_fmt(d)} s from t = {_fmt(a)} s' for a, d in pairs) or 'none'
            else:
                text = f'{_fmt(v)} {unit}'.strip()
            rows.append((where, k, text))
    return rows


def build_report(metrics: dict, sim: dict, processing: dict, image_files, title: str | None = None,
                 source: str = '', topics=None, imported: dict | None = None) -> Report:
    """The page for ``metrics`` (``evaluate_run`` output), the simulator and processing parameters
    (metadata custom_data documents, possibly empty) and the PNG names present (``image_files``).
    ``topics`` (the bag's topic names, optional) lets a caption say when a variant is missing;
    ``imported`` (the ``limu-damping import`` document, optional) describes data not simulated."""
    from limu_damping.offline.process import OPEN_LOOP_PREFIX
    images = set(image_files)
    notes = {}
    if topics is not None and OPEN_LOOP_PREFIX + '/drift' not in topics:
        notes['fig6_7_drift_error.png'] = (
            ' This run was processed without the evaluation variants (`process --no-variants`): '
            'the right panel repeats the damped estimate, it is not an open-loop run.')
        notes['allan.png'] = (' Without the open-loop variant the "smoothed" curve is the '
                              'drift-compensated output.')
    scenario = sim.get('scenario', 'unknown scenario')
    if not sim and imported:
        default_title = f'limu_damping evaluation: imported {imported.get("format", "")} data'
    else:
        default_title = f'limu_damping evaluation: {scenario} run'
    rep = Report(title or default_title)

    rep.h(1, 'Run')
    dur = sim.get('duration_s')
    if sim:
        desc = f'Scenario {scenario}, {_fmt(dur)} s simulated, seed {_fmt(sim.get("seed"))}. '
    elif imported:
        desc = (f'Data imported by `limu-damping import {imported.get("format", "?")}` from '
                f'{imported.get("imu_file", "?")}'
                + (f' and {imported["gnss_file"]}' if imported.get('gnss_file') else '')
                + f': {_fmt(imported.get("duration_s"))} s of IMU data at '
                f'{_fmt(imported.get("imu_rate_hz"))} Hz, {_fmt(imported.get("gnss_fixes"))} GNSS '
                'fixes. ')
    else:
        desc = 'No simulator parameters in the bag (not a simulated run?). '
    sec = processing.get('secondary')
    has_secondary = any(k.startswith('secondary.') for k in metrics)
    if not processing:
        desc += ('No processing parameters in the bag (not written by `limu-damping process`, e.g. '
                 'a live recording): the outputs were evaluated as recorded. ')
    if sec:
        desc += ('Processed by the primary and the secondary level'
                 f' (damping mode {sec.get("damping_mode", "?")}).')
    elif processing:
        desc += 'Processed by the primary level only.'
    if not has_secondary:
        desc = desc.rstrip() + ' No secondary-level outputs were evaluated.'
    rep.p(desc)
    if source:
        rep.p(f'Processed bag: {source}')
    inputs = processing.get('inputs') or {}
    if inputs and not inputs.get('copied', True):
        rep.p(f"Inputs (raw IMU, GPS, truth) read from the bag it references: {inputs.get('path')}")
    if processing.get('alignment'):
        from limu_damping.offline.process import alignment_line
        rep.p(alignment_line(processing['alignment']).capitalize() + '.')
    evaluated = metrics.get('bag')
    if evaluated and (not source or Path(evaluated).resolve() != Path(source).resolve()):
        rep.p(f'Metrics and plots were computed from: {evaluated} (a separate `evaluate`).')
    ref = metrics.get('reference')
    if ref:
        has = [w for w, k in (('position', True), ('velocity', ref.get('velocity')),
                              ('attitude', ref.get('attitude'))) if k]
        rep.p(f'Navigation compared with: {ref.get("source", "?")} ({", ".join(has)}; '
              f'{_fmt(ref.get("samples"))} samples), interpolated at the navigation output stamps '
              '(docs/evaluation.md).')
    elif 'reference' in metrics:
        rep.p('No reference trajectory: the navigation errors are not available (give '
              '`--reference-topic` or `--reference-file`).')
    rows = (_param_rows(sim, _SIM_KEYS, 'simulator') + _param_rows(processing.get('primary', {}),
            _PRIMARY_KEYS, 'primary') +
            ([('primary', 'calibration_s (free-run variant)', f'{_fmt(processing["calibration_s"])} s')]
             if 'calibration_s' in processing and 'primary.free_run_reduction' in metrics else []) +
            _param_rows(sec or {}, _SECONDARY_KEYS, 'secondary'))
    if rows:
        rep.table(('level', 'parameter', 'value'), rows)

    rep.h(1, 'Targets')
    rep.p('The figures with a target. A single run is one sample: the primary targets are judged '
          'on 1 h static runs (5 seeds) and ANEES on clean-GPS vehicle runs.')
    trows = []
    for t in targets(metrics, sim.get('scenario')):
        trows.append((t.metric, _fmt(t.value), t.rule, t.verdict, t.note))
    rep.table(('metric', 'value', 'target', 'verdict', 'note'), trows)

    events = metrics.get('faults.events')
    if events is not None:
        rep.h(1, 'Faults flagged by the nodes')
        if events:
            rep.p('From the /diagnostics the run recorded (a report a second per node, stamped with '
                  'the data time). A fault stays named for 10 s after its last event, so the end is '
                  'late by up to that; times in s from the first raw Imu sample. The position-error plot '
                  'shades the same stretches.')
            rep.table(('node', 'fault or state', 'level', 'from (s)', 'to (s)', 'reports'),
                      [(e['node'], e['kind'], e['level'], _fmt(e['start_s']), _fmt(e['end_s']),
                        str(e['reports'])) for e in events])
        else:
            rep.p('The run recorded /diagnostics and no node reported a fault (every report OK).')

    checks = processing.get('input_checks')
    if checks is not None:
        rep.h(1, 'Input checks (limu-damping process)')
        rows = [(level, kind, str(n)) for level, counts in checks.items()
                for kind, n in sorted(counts.items()) if n]
        if rows:
            rep.p("What the nodes' input checks rejected, replaced or flagged in this bag, counted by "
                  '`process` over the same input path the live nodes run (docs/input_checks.md).')
            rep.table(('level', 'check', 'count'), rows)
        else:
            rep.p("Every input message passed the nodes' input checks.")

    rep.h(1, 'All metrics')
    rep.p('Every figure `limu-damping evaluate` produced for this run; what it could not compute '
          'is in the next table.')
    rep.table(('metric', 'value', 'unit', 'meaning'), metric_rows(metrics))
    missing = metrics.get('not_available') or {}
    if missing:
        rep.h(1, 'Not available')
        rep.p('Figures `limu-damping evaluate` could not compute for this run, and why (n/a on '
              "this page; left out of metrics.json's figures and listed under not_available).")
        rep.table(('metric', 'why not', 'meaning'),
                  [(name, why, METRIC_INFO.get(name, ('', ''))[0]) for name, why in
                   sorted(missing.items())])

    for section, heading, intro in (
            ('primary', 'Primary level (gyro channels)',
             "The paper's bench-test figures: smoothing of the quantized output, drift estimation and "
             'the angular error it removes.'),
            ('secondary', 'Secondary level (SINS/GPS filter)',
             f"Navigation errors against the reference with the filter's ±3σ bounds; time counts "
             f'from the first navigation output (after the alignment); '
             f'{_fmt(metrics.get("secondary.gps_flagged"))} GPS updates flagged as outliers.')):
        figs = [f for f in FIGURES if f.section == section and f.file in images]
        if not figs:
            continue
        rep.h(1, heading)
        rep.p(intro)
        for f in figs:
            rep.img(f.file, f.caption, f.how_to_read + notes.get(f.file, ''))
    extra = sorted(images - _KNOWN)
    if extra:
        rep.h(1, 'Other plots')
        for name in extra:
            rep.img(name, Path(name).stem.replace('_', ' '), 'see the plot title and axes.')

    full = {'simulator': sim, 'processing': processing}
    rep.pre('All parameters (metadata.yaml custom_data)', json.dumps(full, indent=1, sort_keys=True,
                                                                     default=str))
    return rep


# ----------------------------------------------------------------------------- entry point

def _read_custom(bag: Path) -> tuple[dict, dict, dict, list[str]]:
    from limu_damping.offline.import_data import IMPORT_KEY
    from limu_damping.offline.linked_bag import open_processed
    from limu_damping.offline.process import PROCESSING_KEY, SIMULATOR_KEY, read_custom_json
    with open_processed(bag) as reader:
        return (read_custom_json(reader, SIMULATOR_KEY), read_custom_json(reader, PROCESSING_KEY),
                read_custom_json(reader, IMPORT_KEY), list(reader.topics))


def write_report(bag: str | Path, out: str | Path, *, metrics_file: str | Path | None = None,
                 plots_dir: str | Path | None = None, overwrite: bool = False,
                 title: str | None = None, html_page: bool = True, reference=None) -> Path:
    """Write ``out/report.md`` (and ``out/report.html``) for the processed bag ``bag``.

    Parameters
    ----------
    bag : path
        A processed bag (output of ``limu-damping process``).
    out : path
        Report folder, created; an existing one is refused unless ``overwrite`` (then replaced).
    metrics_file, plots_dir : path, optional
        An earlier ``evaluate`` output to reuse (metrics JSON; its PNG folder, copied into ``out``).
        Without ``metrics_file`` the bag is evaluated here and ``out/metrics.json`` written.
    title : str, optional
        Page title (default: from the scenario).
    reference : ReferenceOptions, optional
        The reference to evaluate against (:mod:`limu_damping.offline.reference`; default: the
        simulator's truth in the bag). Not used with ``metrics_file``.

    Returns
    -------
    Path
        The Markdown page.
    """
    bag, out = Path(bag), Path(out)
    if not (bag / 'metadata.yaml').is_file():
        raise FileNotFoundError(f'{bag} is not a bag folder (no metadata.yaml); give the output of '
                                '`limu-damping process`')
    if plots_dir is not None and metrics_file is None:
        raise ValueError('--plots needs --metrics (the evaluation they came from)')
    if out.exists():
        if not overwrite:
            raise OutputRefusedError(f'{out} exists; not overwriting (use --overwrite)')
        if (out / 'metadata.yaml').exists() or out.resolve() in (bag.resolve(), *bag.resolve().parents):
            raise OutputRefusedError(f'refusing to replace {out}: it holds a bag')
    check_output_folder(out, overwrite=True, what='report folder')
    sim, processing, imported, topics = _read_custom(bag)
    # read a reused evaluation before ``out`` is replaced: it may live inside ``out`` (re-rendering)
    reused = None
    if metrics_file is not None:
        text = Path(metrics_file).read_text()
        pngs = {p.name: p.read_bytes() for p in sorted(Path(plots_dir).glob('*.png'))} if plots_dir else {}
        reused = (json.loads(text), text, pngs)
    # built in a temporary sibling, moved to ``out`` when complete: a failure leaves no folder
    with output_dir(out) as tmp:
        if reused is None:
            from limu_damping.offline.evaluate import dump_metrics, evaluate_run
            from limu_damping.offline.reference import ReferenceOptions
            metrics = evaluate_run(bag, tmp, reference or ReferenceOptions())
            dump_metrics(metrics, tmp / 'metrics.json')
        else:
            metrics, text, pngs = reused
            (tmp / 'metrics.json').write_text(text)
            for name, data in pngs.items():
                (tmp / name).write_bytes(data)
        images = sorted(p.name for p in tmp.glob('*.png'))
        rep = build_report(metrics, sim, processing, images, title=title, source=str(bag),
                           topics=topics, imported=imported)
        (tmp / 'report.md').write_text(rep.to_markdown(), encoding='utf-8')
        if html_page:
            (tmp / 'report.html').write_text(rep.to_html(), encoding='utf-8')
    page = out / 'report.md'
    return page
