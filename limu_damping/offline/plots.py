"""Plots of an evaluated run (matplotlib, Agg backend): the paper's Figs. 4-7 analogues and more.

Every function takes plain arrays and writes one PNG; axes carry units, every line a legend entry.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ARCSEC = np.pi / 180.0 / 3600.0
DEG_PER_H = np.pi / 180.0 / 3600.0
AXES = ('x', 'y', 'z')
COLORS = ('tab:blue', 'tab:orange', 'tab:green')


def _finish(fig, path):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def raw_vs_smoothed(t_s, raw_rate_b, smooth_rate_b, path, axis=2, window_s=2.0, start_s=10.0):
    """Fig. 4: gyro output (arcsec), raw vs smoothed, over a short window after the warm-up.

    Top: the accumulated angle over the window (the RLG's pulse staircase vs the smoothed angle).
    Bottom: the per-sample increments.
    """
    t0 = t_s[0] + min(start_s, max(t_s[-1] - t_s[0] - window_s, 0.0))
    sel = (t_s >= t0) & (t_s <= t0 + window_s)
    dt = np.diff(t_s, prepend=t_s[0] - np.median(np.diff(t_s[:100])))
    raw = raw_rate_b[sel, axis] * dt[sel] / ARCSEC
    smooth = smooth_rate_b[sel, axis] * dt[sel] / ARCSEC
    tt = t_s[sel] - t0
    fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    axs[0].step(tt, np.cumsum(raw), where='post', color='0.6', lw=0.8,
                label=f'raw accumulated angle, gyro {AXES[axis]}')
    axs[0].plot(tt, np.cumsum(smooth), color='k', lw=1.5, label='smoothed (adaptive Gram)')
    axs[0].set_ylabel('angle since window start, arcsec')
    axs[0].set_title(f'Gyro output, raw vs adaptive polynomial smoothing (paper Fig. 4), '
                     f'{window_s:g} s window from t = {t0 - t_s[0]:.0f} s')
    axs[1].plot(tt, raw, color='0.6', lw=0.6, label='raw increment per sample')
    axs[1].plot(tt, smooth, color='k', lw=1.2, label='smoothed increment per sample')
    axs[1].set_ylabel('increment, arcsec')
    axs[1].set_xlabel('time in window, s')
    for ax in axs:
        ax.legend(loc='upper left', fontsize=8)
        ax.grid(alpha=0.3)
    return _finish(fig, path)


def true_drift(t_s, drift_true_b, path, t_est_s=None, drift_est_b=None):
    """Fig. 5: the true gyro drift per axis (deg/h), optionally with the estimate."""
    fig, ax = plt.subplots(figsize=(9, 4))
    for a in range(3):
        ax.plot(t_s / 60.0, drift_true_b[:, a] / DEG_PER_H, color=COLORS[a], label=f'true drift {AXES[a]}')
        if drift_est_b is not None:
            ax.plot(t_est_s / 60.0, drift_est_b[:, a] / DEG_PER_H, color=COLORS[a], ls='--', lw=1,
                    label=f'estimate {AXES[a]}')
    ax.set_xlabel('time, min')
    ax.set_ylabel('gyro drift, deg/h')
    ax.set_title('Instrumental gyro drift (paper Fig. 5)')
    ax.legend(ncol=2, fontsize=8)
    ax.grid(alpha=0.3)
    return _finish(fig, path)


def drift_error(t_s, err_damped_b, err_open_b, sigma_opt_t_s, sigma_opt, path):
    """Figs. 6 and 7: drift-estimate error with and without damping (deg/h), with the optimal 1-sigma."""
    fig, axs = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, err, title in ((axs[0], err_damped_b, 'with damping (paper Fig. 6)'),
                           (axs[1], err_open_b, 'without damping, K_ω = 0 (paper Fig. 7)')):
        for a in range(3):
            ax.plot(t_s / 60.0, err[:, a] / DEG_PER_H, color=COLORS[a], lw=1, label=f'axis {AXES[a]}')
        if sigma_opt is not None:
            s = np.asarray(sigma_opt) / DEG_PER_H
            ax.plot(np.asarray(sigma_opt_t_s) / 60.0, s, 'k--', lw=1, label='±σ optimal filter')
            ax.plot(np.asarray(sigma_opt_t_s) / 60.0, -s, 'k--', lw=1)
        ax.set_title(title)
        ax.set_xlabel('time, min')
        ax.grid(alpha=0.3)
    axs[0].set_ylabel('drift estimate error, deg/h')
    axs[0].legend(fontsize=8)
    lim = np.nanpercentile(np.abs(np.concatenate([err_damped_b, err_open_b])) / DEG_PER_H, 99) * 1.5
    if np.isfinite(lim) and lim > 0:
        axs[0].set_ylim(-lim, lim)
    return _finish(fig, path)


def allan(curves, path, title='Allan deviation of the gyro output'):
    """Allan deviation curves: ``curves`` = list of (label, tau_s, adev_rad_per_s).

    Dotted guides through the first curve show the slopes a reader looks for: -1 (quantization,
    anchored at its shortest tau) and -1/2 (angle random walk, anchored at its longest tau).
    """
    fig, ax = plt.subplots(figsize=(7, 5))
    for label, tau, adev in curves:
        ax.loglog(tau, adev / DEG_PER_H, label=label)
    if curves and len(curves[0][1]) >= 2:
        tau, adev = np.asarray(curves[0][1], float), np.asarray(curves[0][2], float) / DEG_PER_H
        ax.loglog(tau, adev[0] * tau[0] / tau, ':', color='0.4', lw=1,
                  label='slope −1 (quantization)')
        ax.loglog(tau, adev[-1] * np.sqrt(tau[-1] / tau), '-.', color='0.4', lw=1,
                  label='slope −1/2 (angle random walk)')
        ax.set_ylim(np.nanmin([np.nanmin(np.asarray(c[2]) / DEG_PER_H) for c in curves]) / 2,
                    np.nanmax(adev) * 2)
    ax.set_xlabel('averaging time τ, s')
    ax.set_ylabel('Allan deviation, deg/h')
    ax.set_title(title)
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8)
    return _finish(fig, path)


def angular_error(t_s, err_raw_b, err_corr_b, path):
    """Angular error of each channel (arcsec): raw vs corrected."""
    fig, axs = plt.subplots(1, 2, figsize=(11, 4))
    for a in range(3):
        axs[0].plot(t_s / 60.0, err_raw_b[:, a] / ARCSEC, color=COLORS[a], label=f'raw {AXES[a]}')
        axs[1].plot(t_s / 60.0, err_corr_b[:, a] / ARCSEC, color=COLORS[a], label=f'corrected {AXES[a]}')
    for ax, title in zip(axs, ('raw channel', 'smoothed + drift-compensated channel')):
        ax.set_xlabel('time, min')
        ax.set_ylabel('angular error, arcsec')
        ax.set_title(f'Gyro angular error: {title}')
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _finish(fig, path)


def error_with_bounds(t_s, err, sigma, labels, unit, title, path, markers_t_s=None, marker_label=None,
                      spans=()):
    """Rows of (error, ±3σ) against time: ``err``/``sigma`` of shape (n, k), one subplot per column.
    ``spans``: ``(start_s, end_s, name)`` stretches shaded on every row (faults the nodes flagged),
    named on the top row."""
    k = err.shape[1]
    fig, axs = plt.subplots(k, 1, figsize=(9, 2.2 * k + 0.6), sharex=True)
    axs = np.atleast_1d(axs)
    for j in range(k):
        ax = axs[j]
        for n_span, (a, b, name) in enumerate(spans):
            # a report a second: a one-report event still gets a visible second
            ax.axvspan(a / 60.0, max(b, a + 1.0) / 60.0, color='tab:orange', alpha=0.18, lw=0,
                       label='fault flagged (/diagnostics)' if n_span == 0 else None)
            if j == 0:
                ax.annotate(name, (a / 60.0, 1.0), xycoords=('data', 'axes fraction'), fontsize=6,
                            rotation=90, va='top', ha='right', color='tab:orange')
        ax.plot(t_s / 60.0, err[:, j], color=COLORS[j % 3], lw=1, label=f'{labels[j]} error')
        if sigma is not None:
            ax.fill_between(t_s / 60.0, -3 * sigma[:, j], 3 * sigma[:, j], color='0.85', label='±3σ')
        if markers_t_s is not None and len(markers_t_s):
            ax.plot(np.asarray(markers_t_s) / 60.0, np.zeros(len(markers_t_s)), 'rx', ms=4,
                    label=marker_label or 'rejected')
        ylabel = f'{labels[j]}, {unit}'
        if sigma is not None:
            # A large initial sigma (or a short start-up error) would flatten the rest of the run:
            # scale to most of the run; clip only the start of the band, never the error — an error
            # transient far beyond that goes on a symlog axis (linear inside +-lim) instead.
            body = 1.5 * max(np.nanpercentile(np.abs(err[:, j]), 90),
                             np.nanpercentile(3 * sigma[:, j], 75))
            peak = np.nanmax(np.abs(err[:, j]))
            if np.isfinite(body) and body > 0 and peak > 4 * body:
                ax.set_yscale('symlog', linthresh=body, linscale=2.0)
                ax.set_ylim(-1.3 * peak, 1.3 * peak)
                ylabel += f'\n(symlog beyond ±{body:.2g})'
            else:
                lim = max(1.25 * peak, body)
                if np.isfinite(lim) and 0 < lim < np.nanmax(3 * sigma[:, j]):
                    ax.set_ylim(-lim, lim)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc='upper right')
    axs[0].set_title(title)
    axs[-1].set_xlabel('time, min')
    return _finish(fig, path)


def traces(t_s, values, labels, ylabel, title, path):
    """Generic traces (e.g. the adaptive damping coefficients Lambda).

    Columns equal to an earlier one are drawn once with the labels joined (15 coinciding Lambda lines
    would otherwise hide each other behind a 15-entry legend); line styles cycle with the colours so
    that more than ten traces stay distinguishable.
    """
    values = np.asarray(values, float)
    groups: list[list[int]] = []
    for j in range(values.shape[1]):
        for g in groups:
            if np.array_equal(values[:, g[0]], values[:, j], equal_nan=True):
                g.append(j)
                break
        else:
            groups.append([j])
    fig, ax = plt.subplots(figsize=(9, 4))
    styles = ('-', '--', ':')
    for i, g in enumerate(groups):
        name = (f'all {len(g)}: {labels[g[0]]} … {labels[g[-1]]}' if len(g) == values.shape[1] > 3
                else ' = '.join(labels[j] for j in g))
        ax.plot(t_s / 60.0, values[:, g[0]], lw=1.2, ls=styles[(i // 10) % 3], label=name)
    ax.set_xlabel('time, min')
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=3 if len(groups) > 4 else 1)
    return _finish(fig, path)
