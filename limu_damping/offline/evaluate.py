"""Evaluate a processed bag against a reference: metrics (JSON-ready dict) and plots.

Reads what ``limu-damping process`` wrote (:mod:`limu_damping.offline.process`): raw and corrected
IMU, the drift estimates, the free-run and open-loop variants, and, in a simulated bag, the truth
topics and the simulator parameters (metadata.yaml custom_data, for the optimal bound). The
navigation is compared with a reference (:mod:`limu_damping.offline.reference`: the simulator's
truth, a topic of the bag or a file). What needs an input the bag lacks (the simulator's truth for
the primary's angular and drift errors and the optimal bound, a reference velocity or attitude, the
per-epoch records only ``process`` writes) is listed under ``not_available`` with the reason
(docs/evaluation.md). Metric names: ``primary.*`` and ``secondary.*``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize import nnls

from limu_damping.core.common.imu_stream import increments_from_rates
from limu_damping.io.bag import BagReader
from limu_damping.offline import metrics as ev
from limu_damping.offline import plots
from limu_damping.offline.evaluate_secondary import evaluate_secondary
from limu_damping.offline.fault_events import fault_events
from limu_damping.offline.process import (
    FREE_RUN_PREFIX,
    OPEN_LOOP_PREFIX,
    PROCESSING_KEY,
    SIMULATOR_KEY,
    read_custom_json,
)
from limu_damping.offline.reference import ReferenceOptions, load_reference

DEG_PER_H = ev.DEG_PER_H
ARCSEC = ev.ARCSEC
HORIZONS_S = (60.0, 600.0, 3600.0)
BOUND_HORIZONS_S = (600.0, 3600.0)
ALLAN_FIT_MIN_TAU_S = 1.0
RESIDUAL_WINDOW_S = 60.0


def fit_allan_noise(tau, adev):
    """Quantization Q (rad), ARW N (rad/sqrt(s)) and rate random walk K from an Allan curve.

    Least squares (non-negative) of sigma^2 tau^2 = 3 Q^2 + N^2 tau + K^2 tau^3 / 3, each point
    weighted by its own value (relative error), so that no single slope dominates.
    """
    y = (adev * tau) ** 2
    A = np.stack([3.0 * np.ones_like(tau), tau, tau ** 3 / 3.0], axis=1) / y[:, None]
    coef, _ = nnls(A, np.ones_like(tau))
    q2, n2, k2 = coef
    return float(np.sqrt(q2)), float(np.sqrt(n2)), float(np.sqrt(k2))


def _imu_increments(reader, topic, nominal_dt_ns, gap_ns=None):
    imu = reader.read_imu(topic)
    gap_ns = 5 * nominal_dt_ns if gap_ns is None else gap_ns
    return imu.t_ns, increments_from_rates(imu.t_ns, imu.angular_velocity, nominal_dt_ns, gap_ns)


def truth_model_from_sim(sim: dict, epoch_s: float, imu_rate_hz: float) -> ev.DriftTruthModel:
    """The optimal filter's knowledge of the simulated gyro (SI)."""
    lo, hi = sim.get('gyro_turn_on_drift_deg_per_h', [0.1, 0.5])
    # RMS of a magnitude uniform in [lo, hi] (random sign): the honest prior of the turn-on drift.
    turn_on_rms = np.sqrt((hi ** 3 - lo ** 3) / (3.0 * (hi - lo))) if hi > lo else hi
    pulse = sim.get('gyro_pulse_weight_arcsec', 3.3) * ARCSEC
    readout_var = pulse ** 2 / (6.0 if sim.get('gyro_random_readout', True) else 12.0)
    # The optimal filter averages every sample's readout error within an epoch.
    samples_per_epoch = max(epoch_s * imu_rate_hz, 1.0)
    return ev.DriftTruthModel(
        arw_rad_per_sqrt_s=sim.get('gyro_arw_deg_per_sqrt_h', 0.003) * np.pi / 180.0 / 60.0,
        gm_sigma_rad_per_s=sim.get('gyro_gm_sigma_deg_per_h', 0.01) * DEG_PER_H,
        gm_tau_s=sim.get('gyro_gm_tau_s', 1800.0),
        turn_on_sigma_rad_per_s=turn_on_rms * DEG_PER_H,
        angle_noise_rad=float(np.sqrt(readout_var / samples_per_epoch)))


def _missing(reader: BagReader, *topics: str) -> str | None:
    """'the bag has no T' for the first absent topic, or None when all are there."""
    absent = [t for t in topics if t not in reader.topics]
    if not absent:
        return None
    return (f'the bag has no {absent[0]} (simulator truth)' if absent[0].startswith('/limu/truth/')
            else f'the bag has no {absent[0]}')


def evaluate_primary(reader: BagReader, plots_dir: Path | None, na: dict | None = None) -> dict:
    """``primary.*`` metrics and the paper's Figs. 4-7 analogues. What needs the simulator's truth
    (angular and drift errors, the optimal bound) is computed only when the bag has it; otherwise
    its names go into ``na`` with the reason (:data:`NEEDS`)."""
    na = {} if na is None else na
    cfg = read_custom_json(reader, PROCESSING_KEY)
    prim = cfg.get('primary', {})
    sim = read_custom_json(reader, SIMULATOR_KEY)
    # 0 = auto: a live primary measured it from the stamps and recorded its parameter as given
    rate_hz = float(prim.get('imu_rate_hz') or sim.get('imu_rate_hz') or 1000.0)
    nominal_dt_ns = int(round(1e9 / rate_hz))
    in_topic = prim.get('input_topic', '/limu/imu/raw')
    out_topic = prim.get('output_topic', '/limu/imu/corrected')
    drift_topic = prim.get('drift_topic', '/limu/drift')
    epoch_s = float(prim.get('epoch_s', 2.0))
    cal_s = float(cfg.get('calibration_s', 600.0))
    m: dict = {}
    why = _missing(reader, in_topic, out_topic)
    if why is not None:
        na['primary.*'] = why
        return m

    t_raw, th_raw = _imu_increments(reader, in_topic, nominal_dt_ns)
    t_cor, th_cor = _imu_increments(reader, out_topic, nominal_dt_ns)
    t0 = int(t_raw[0] - nominal_dt_ns)           # start of the first interval
    no_angle = _missing(reader, '/limu/truth/angle')
    e_raw = e_cor = tt = None
    if no_angle is None:
        truth_angle = reader.read_vector3('/limu/truth/angle')
        tt = truth_angle['t_ns']
        e_raw = ev.angular_error(t_raw, th_raw, tt, truth_angle['xyz'])
        e_cor = ev.angular_error(t_cor, th_cor, tt, truth_angle['xyz'])
        red = ev.error_reduction(e_raw, e_cor)
        m['primary.angular_error_reduction'] = float(np.min(red))
        m['primary.angular_error_reduction_per_axis'] = red.tolist()
        m['primary.final_angular_error_raw_arcsec'] = (e_raw[-1] / ARCSEC).tolist()
        m['primary.final_angular_error_corrected_arcsec'] = (e_cor[-1] / ARCSEC).tolist()
        # the drift each stream hands on (what the secondary level has to model), any scenario
        for name, e in (('primary.residual_drift_deg_per_h', e_cor),
                        ('primary.raw_residual_drift_deg_per_h', e_raw)):
            rd = ev.residual_drift(tt, e, t0, RESIDUAL_WINDOW_S)
            if rd is None:
                na[name] = f'the run is shorter than {RESIDUAL_WINDOW_S:g} s'
            else:
                m[name] = (rd / DEG_PER_H).tolist()
    else:
        for name in NEEDS['truth_angle']:
            na[name] = no_angle

    fr_topic = FREE_RUN_PREFIX + '/imu/corrected'
    fr_why = (no_angle or (None if fr_topic in reader.topics else
                           f'the bag has no {fr_topic} (the free-run variant `process` writes '
                           'unless --no-variants)'))
    if fr_why is None and (tt[-1] - t0) * 1e-9 <= cal_s:
        fr_why = f'the run is not longer than the calibration window ({cal_s:g} s)'
    if fr_why is None:
        t_fr, th_fr = _imu_increments(reader, fr_topic, nominal_dt_ns)
        e_fr = ev.angular_error(t_fr, th_fr, tt, truth_angle['xyz'])
        k_cal = int(np.searchsorted(tt, t0 + int(cal_s * 1e9)))
        fr = ev.error_reduction(e_raw, e_fr, start_index=k_cal)
        m['primary.free_run_reduction'] = float(np.min(fr))
        m['primary.free_run_reduction_per_axis'] = fr.tolist()
        m['primary.calibration_s'] = cal_s
    else:
        for name in NEEDS['free_run']:
            na[name] = fr_why

    no_drift = _missing(reader, '/limu/truth/drift', drift_topic)
    sigma_t = err_t = truth_drift = est = None
    if no_drift is None:
        truth_drift = reader.read_vector3('/limu/truth/drift')
        est = reader.read_vector3(drift_topic)
        de = ev.drift_error_at_horizons(est['t_ns'], est['xyz'], truth_drift['t_ns'],
                                        truth_drift['xyz'], t0, HORIZONS_S)
        m['primary.drift_error_deg_per_h'] = {f'{int(h)}s': (v / DEG_PER_H).tolist()
                                              for h, v in de.items()}
    else:
        for name in NEEDS['truth_drift']:
            na[name] = no_drift
    bound_why = no_drift or (None if sim else 'the bag has no simulator parameters (the optimal '
                             'bound needs the simulated noise model)')
    if bound_why is None:
        model = truth_model_from_sim(sim, epoch_s, rate_hz)
        bound_h = [h for h in BOUND_HORIZONS_S if h in de]
        if bound_h:
            sig = ev.optimal_drift_sigma(model, epoch_s, bound_h)
            ratios = np.array([de[h] / sig[h] for h in bound_h])
            m['primary.drift_error_over_bound'] = float(np.sqrt(np.mean(ratios ** 2)))
            m['primary.sigma_opt_deg_per_h'] = {f'{int(h)}s': sig[h] / DEG_PER_H for h in bound_h}
        else:
            bound_why = f'the run is shorter than {BOUND_HORIZONS_S[0]:g} s'
        T = (est['t_ns'] - t0) * 1e-9
        if T.size:
            grid = np.unique(np.clip(np.geomspace(epoch_s, max(T[-1], epoch_s), 60), epoch_s, None))
            sig = ev.optimal_drift_sigma(model, epoch_s, list(grid))
            sigma_t, err_t = grid, np.array([sig[g] for g in grid])
    if bound_why is not None:
        for name in NEEDS['bound']:
            na[name] = bound_why

    # Allan deviation before/after smoothing: the open-loop variant is smoothed but not compensated.
    ol_topic = OPEN_LOOP_PREFIX + '/imu/corrected'
    sm_topic = ol_topic if ol_topic in reader.topics else out_topic
    t_sm, th_sm = (t_cor, th_cor) if sm_topic == out_topic else _imu_increments(reader, sm_topic,
                                                                               nominal_dt_ns)
    allan_m, curves = _allan_metrics(th_raw, th_sm, rate_hz, na)
    m.update(allan_m)

    if plots_dir is not None:
        ts = (t_raw - t0) * 1e-9
        dt = np.diff(t_raw, prepend=t0) * 1e-9
        n_sm = min(len(t_sm), len(t_raw))
        plots.raw_vs_smoothed(ts[:n_sm], th_raw[:n_sm] / dt[:n_sm, None],
                              th_sm[:n_sm] / dt[:n_sm, None], plots_dir / 'fig4_raw_vs_smoothed.png')
        plots.allan(curves, plots_dir / 'allan.png', title='Allan deviation, gyro z: raw vs '
                    'smoothed (before drift compensation)')
        if truth_drift is not None:
            plots.true_drift((truth_drift['t_ns'] - t0) * 1e-9, truth_drift['xyz'],
                             plots_dir / 'fig5_true_drift.png', (est['t_ns'] - t0) * 1e-9,
                             est['xyz'])
            err_d = _drift_error_series(est, truth_drift)
            ol_drift = OPEN_LOOP_PREFIX + '/drift'
            err_o = (_drift_error_series(reader.read_vector3(ol_drift), truth_drift)
                     if ol_drift in reader.topics else err_d)
            n_e = min(len(err_d), len(err_o))
            plots.drift_error((est['t_ns'][:n_e] - t0) * 1e-9, err_d[:n_e], err_o[:n_e], sigma_t,
                              err_t, plots_dir / 'fig6_7_drift_error.png')
        if e_raw is not None:
            plots.angular_error((tt - t0) * 1e-9, e_raw, e_cor, plots_dir / 'angular_error.png')
    return m


#: Metric names per requirement (what is listed as not available when the requirement is missing).
NEEDS = {
    'truth_angle': ('primary.angular_error_reduction', 'primary.angular_error_reduction_per_axis',
                    'primary.final_angular_error_raw_arcsec',
                    'primary.final_angular_error_corrected_arcsec',
                    'primary.residual_drift_deg_per_h', 'primary.raw_residual_drift_deg_per_h'),
    'free_run': ('primary.free_run_reduction', 'primary.free_run_reduction_per_axis'),
    'truth_drift': ('primary.drift_error_deg_per_h',),
    'bound': ('primary.drift_error_over_bound', 'primary.sigma_opt_deg_per_h'),
    'allan': ('primary.allan_quantization_ratio', 'primary.allan_arw_ratio',
              'primary.allan_arw_deg_per_sqrt_h', 'primary.allan_quantization_arcsec'),
}


def _allan_metrics(th_raw, th_sm, rate_hz: float, na: dict) -> tuple[dict, list]:
    """Allan quantization and ARW figures of gyro z, raw vs smoothed, and the curves; a ratio whose
    fit has no term (N fitted as 0, or too few points at tau >= 1 s) is NaN and listed in ``na``."""
    m: dict = {}
    curves = []
    allan = {}
    for label, th in (('raw', th_raw), ('smoothed', th_sm)):
        rate = th[:, 2] * rate_hz
        tau, adev = ev.allan_deviation(rate, rate_hz)
        # Fit the noise terms where the smoother's own response (tau < ~4 windows) is gone.
        fit = tau >= ALLAN_FIT_MIN_TAU_S
        q, n, k = fit_allan_noise(tau[fit], adev[fit]) if fit.sum() >= 4 else (np.nan,) * 3
        allan[label] = (q, n, float(adev[0]))
        curves.append((f'{label} gyro z', tau, adev))
    # Quantization: Allan deviation at the shortest tau (1 sample), where quantization dominates;
    # ARW: the fitted N of the two curves (same data: the ratio should be 1 if nothing leaks).
    n_raw, n_sm = allan['raw'][1], allan['smoothed'][1]
    m['primary.allan_quantization_ratio'] = (allan['raw'][2] / allan['smoothed'][2]
                                             if allan['smoothed'][2] > 0 else float('nan'))
    if np.isfinite(n_raw) and np.isfinite(n_sm) and n_raw > 0 and n_sm > 0:
        m['primary.allan_arw_ratio'] = n_sm / n_raw
    else:
        m['primary.allan_arw_ratio'] = float('nan')
        which = [lab for lab, v in (('raw', n_raw), ('smoothed', n_sm)) if not v > 0]
        na['primary.allan_arw_ratio'] = (
            'the run is too short for an Allan fit at tau >= 1 s' if not np.isfinite(n_raw) else
            f'the Allan fit found no angle-random-walk term in the {" and ".join(which)} gyro z '
            'curve (at tau >= 1 s another term dominates, e.g. the motion of a moving base)')
    if not np.isfinite(m['primary.allan_quantization_ratio']):
        na['primary.allan_quantization_ratio'] = 'the smoothed gyro z output is constant'
    # the fitted terms per curve; a term the fit set to 0 (or could not fit) is left out
    for name, k, scale in (('primary.allan_arw_deg_per_sqrt_h', 1, 180.0 / np.pi * 60.0),
                           ('primary.allan_quantization_arcsec', 0, 1.0 / ARCSEC)):
        fitted = {lab: v[k] * scale for lab, v in allan.items() if np.isfinite(v[k]) and v[k] > 0}
        if fitted:
            m[name] = fitted
        else:
            na[name] = ('the Allan fit found no such term in either gyro z curve (or none could '
                        'be fitted)')
    return m, curves


def _drift_error_series(est, truth_drift):
    return est['xyz'] - np.stack([np.interp(est['t_ns'], truth_drift['t_ns'], truth_drift['xyz'][:, a])
                                  for a in range(3)], axis=1)


#: Entries of :func:`evaluate_run`'s dict that are not per-run figures: the bag's path, the
#: reference, the fault events and the metrics not available.
NOT_METRICS = ('bag', 'reference', 'faults.events', 'not_available')


def evaluate_run(path: str | Path, plots_dir: str | Path | None = None,
                 reference: ReferenceOptions = ReferenceOptions()) -> dict:  # noqa: B008 - frozen
    """All metrics of a processed bag (see the module docstring) against the reference chosen by
    ``reference`` (default: the simulator's truth when the bag has it).

    Besides the metrics the dict holds ``bag`` (the path), ``reference`` (what the navigation was
    compared with, or None) and ``not_available`` (metric name -> why it could not be computed):
    a metric is either a finite number (or list/dict of them) or named there, never NaN or 0 in its
    place."""
    plots_dir = None if plots_dir is None else Path(plots_dir)
    na: dict = {}
    from limu_damping.offline.linked_bag import open_processed
    # the output bag with the input bag it references (truth, raw IMU, GPS)
    with open_processed(path) as reader:
        ref = load_reference(reader, reference)
        metrics = {'bag': str(path)}
        metrics.update(evaluate_primary(reader, plots_dir, na))
        events = fault_events(reader)
        metrics.update(evaluate_secondary(reader, plots_dir, fault_events=events, reference=ref,
                                          na=na))
        metrics['reference'] = None if ref is None or 'secondary.*' in na else {
            'source': ref.source, 'samples': len(ref),
            'start_s': ref.t_ns[0] * 1e-9 if len(ref) else None,
            'end_s': ref.t_ns[-1] * 1e-9 if len(ref) else None,
            'velocity': ref.vel_enu is not None, 'attitude': ref.quat_nb is not None}
        if '/diagnostics' in reader.topics:
            # what the nodes flagged (live recordings); times from the first raw Imu (the bag may
            # start earlier: a node's stamp-0 report before its first input)
            t0 = reader.start_ns
            if '/limu/imu/raw' in reader.topics:
                t0 = next(reader.raw_messages(['/limu/imu/raw']))[2]
            metrics['faults.flagged'] = len(events)
            metrics['faults.events'] = [e.as_row(t0) for e in events]
    for name in list(metrics):
        v = metrics[name]
        if isinstance(v, (float, np.floating)) and not np.isfinite(v):
            del metrics[name]
            na.setdefault(name, 'not computable on this run (the value is not finite)')
    metrics['not_available'] = {k: na[k] for k in sorted(na) if k not in metrics}
    return metrics


def dump_metrics(metrics: dict, path: str | Path) -> None:
    """Write metrics as JSON (numbers only, NaN as null)."""
    import json

    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, float) and not np.isfinite(v):
            return None
        if isinstance(v, (np.floating, np.integer)):
            return clean(v.item())
        return v
    from limu_damping.io.atomic import write_text
    write_text(path, json.dumps(clean(metrics), indent=2))

