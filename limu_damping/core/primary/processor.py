"""Primary processing of the three gyro channels (docs/algorithms.md, Gram smoothing; Drift filter).

Per sample: input checks (:mod:`~limu_damping.core.primary.classify`) -> the channels
(:mod:`~limu_damping.core.primary.channels`: integer angle counts, adaptive Gram smoothing, drift
compensation) -> corrected increments; ``dv_b`` is passed through unchanged. The corrected
increments carry the attitude and the short-bin spreads (:mod:`~limu_damping.core.primary.motion`).
Per epoch (the :class:`~limu_damping.core.primary.epoch.EpochClock`): stationarity
(:mod:`~limu_damping.core.primary.stationarity`), the attitude of the Earth-rate projection and its
uncertainty (:mod:`~limu_damping.core.primary.attitude`: a fix from outside, the carried attitude
re-levelled at stops, the bench), one epoch of the per-axis drift filters with the Earth-rate
invariant (:mod:`~limu_damping.core.primary.drift_bank`) -> the new compensation (``K_omega``).

:class:`PrimaryProcessor` is the façade that wires these parts; :meth:`PrimaryProcessor.process` gives
identical numbers for any split of the input into calls (one sample or 10^6).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from limu_damping.core.primary import jit
from limu_damping.core.primary import motion as mo
from limu_damping.core.primary.attitude import AttitudeFix, AttitudeSource
from limu_damping.core.primary.channels import channel_bank
from limu_damping.core.primary.classify import (
    KIND_GAP,
    KIND_RESET,
    REJECT_REASONS,
    REJECTED,
    classify_block,
    classify_sample,
)
from limu_damping.core.primary.drift_bank import DriftFilterBank
from limu_damping.core.primary.epoch import EpochClock
from limu_damping.core.primary.epoch_sums import EpochSums
from limu_damping.core.primary.stationarity import StationarityTest
from limu_damping.params.primary import PrimaryConfig, primary_config

__all__ = ['PrimaryProcessor', 'PrimaryOutput', 'DriftEpoch']

_CHUNK = 1 << 16           # samples per internal batch (bounded memory; larger is not faster)
_SCALAR_MAX = 8            # calls with at most this many samples take the per-sample path


@dataclass
class DriftEpoch:
    """Drift estimate at the end of one epoch (what /limu/drift publishes)."""

    t_ns: int
    drift_b: np.ndarray          # total drift estimate, rad/s (compensation applied + residual)
    sigma_b: np.ndarray          # its standard deviation, rad/s
    stationary: bool
    updated: bool                # the invariant was used at this epoch
    omega_axis_b: np.ndarray     # Earth rate projected on the axes (nan before alignment)
    # the own compensation rates in force from t_ns on, rad/s (K_omega times the estimates so far; the
    # external part of tight coupling not included): what the corrected stream has had removed
    compensation_b: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class PrimaryOutput:
    """Accepted samples of one :meth:`PrimaryProcessor.process` call."""

    t_ns: np.ndarray
    dtheta_b: np.ndarray
    dv_b: np.ndarray
    drift_events: list = field(default_factory=list)
    n_rejected: int = 0


class PrimaryProcessor:
    """Three-channel primary processing: smoothing, spike rejection, drift estimation and damping.

    Parameters
    ----------
    config : PrimaryConfig, optional
        From :func:`limu_damping.params.primary.primary_config`; None: its defaults.
    compiled : bool, optional
        Run the channels through the compiled loops (True), the Python/numpy reference (False), or
        the compiled ones where numba is available (None). The numbers are the same.

    Attributes
    ----------
    config : PrimaryConfig
        The configuration in force (``K_omega`` follows :meth:`set_K_omega`, ``smoothing.bypass``
        :meth:`set_bypass`).
    channels, clock, attitude, drift, stationarity_test
        The parts (see the module docstring).
    """

    def __init__(self, config: PrimaryConfig | None = None, *, compiled: bool | None = None):
        self.config = config if config is not None else primary_config()
        c = self.config
        rate = c.stream.imu_rate_hz
        self.gap_ns = int(round(c.stream.gap_factor * 1e9 / rate))
        self.jump_ns = int(round(c.stream.time_jump_back_s * 1e9))
        self.counts = dict.fromkeys(REJECT_REASONS, 0)
        self.n_resets = 0
        self.n_gaps = 0
        self.n_samples = 0
        self.n_epochs = 0
        self.channels = channel_bank(c.smoothing, compiled)
        self.compiled = jit.HAVE_NUMBA if compiled is None else bool(compiled)
        self.clock = EpochClock(c.drift.epoch_s, int(round(1e9 / rate)))
        self.attitude = AttitudeSource(c.attitude, c.latitude_rad, c.drift.initial_sigma_rad_s)
        self.drift = DriftFilterBank(c.drift)
        self.stationarity_test = StationarityTest(c.stationarity, c.latitude_rad)
        self._new_motion()
        self.stationary = False
        self.last_event = None

    def _new_motion(self) -> None:
        self.motion = mo.new_state()
        self.motion[mo.Q:mo.Q + 4] = self.attitude.quat_epoch_start
        self.bin_samples = float(self.config.stationarity.bin_samples)

    @property
    def _carrying(self) -> bool:
        return self.attitude.known and self.config.attitude.carry

    def _reset_state(self) -> None:
        """A time jump back: a new run (the counters and a known bench attitude are kept)."""
        self.channels.reset()
        self.drift.reset()
        self.clock.reset()
        self.attitude.reset()
        self._new_motion()
        self.stationary = False
        self.last_event = None

    def _resync(self) -> None:
        """A gap: restart the smoothing windows and the stationary references, keep the estimates."""
        self.channels.resync()
        self.drift.restart_reference()
        mo.restart_bins(self.motion)
        self.clock.gap()

    # -- processing --------------------------------------------------------------------------------
    def process(self, t_ns, dtheta_b, dv_b) -> PrimaryOutput:
        """Process ``n >= 1`` samples; returns the accepted ones, corrected, and the epochs closed.

        Parameters
        ----------
        t_ns : (n,) int64
            End stamps of the sample intervals.
        dtheta_b, dv_b : (n, 3) float
            Angle (rad) and velocity (m/s) increments over each interval.
        """
        # reshape(-1) / (-1, 3): the same as atleast_1d / atleast_2d for valid input, cheaper per call
        t_ns = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        dth = np.asarray(dtheta_b, dtype=float).reshape(-1, 3)
        dv = np.asarray(dv_b, dtype=float).reshape(-1, 3)
        n = t_ns.size
        if dth.shape[0] != n or dv.shape[0] != n:
            raise ValueError('t_ns, dtheta_b and dv_b must have the same length')
        if n <= _SCALAR_MAX:
            return self._process_scalar(t_ns, dth, dv)
        # outputs written in place, block by block (bounded scratch): the result does not depend on
        # how the input is split
        dst = (np.empty(n, np.int64), np.empty((n, 3)), np.empty((n, 3)))
        events = []
        m = 0
        for j in range(0, n, _CHUNK):
            tb, thb, dvb = t_ns[j:j + _CHUNK], dth[j:j + _CHUNK], dv[j:j + _CHUNK]
            if tb.size <= _SCALAR_MAX:                  # a short tail: the per-sample path, as a call
                o = self._process_scalar(tb, thb, dvb)
                k = o.t_ns.size
                dst[0][m:m + k], dst[1][m:m + k], dst[2][m:m + k] = o.t_ns, o.dtheta_b, o.dv_b
                events += o.drift_events
                m += k
            else:
                m = self._process_block(tb, thb, dvb, dst, m, events)
        if m < n:
            dst = tuple(x[:m].copy() for x in dst)
        return PrimaryOutput(dst[0], dst[1], dst[2], events, n - m)

    def _process_block(self, t_ns, dth, dv, dst, m: int, events: list) -> int:
        """At most ``_CHUNK`` samples: the accepted ones, corrected, go to ``dst`` (``t, dtheta,
        dv`` arrays) from row ``m`` on; returns the next free row."""
        keep, kind = classify_block(t_ns, dth, dv, self.clock.t_last, self.gap_ns, self.jump_ns, self.counts)
        if keep is None and not kind.any():
            # the usual case: every sample accepted, no reset or gap: one contiguous clean run
            k = t_ns.size
            self._run(t_ns, dth, dv, events, dst[1][m:m + k])
            dst[0][m:m + k] = t_ns                      # copies: never a view of the caller's buffers
            dst[2][m:m + k] = dv
            self.n_samples += k
            return m + k
        if keep is None:
            keep = np.ones(t_ns.size, dtype=bool)
        idx = np.flatnonzero(keep)
        # split at resets and gaps (rare): each piece is a clean run
        cuts = np.flatnonzero(kind[idx] > 0)
        bounds = np.concatenate(([0], cuts, [idx.size]))
        for a, b in zip(bounds[:-1], bounds[1:]):
            if a == b:
                continue
            first = idx[a]
            if kind[first] == KIND_RESET:
                self.n_resets += 1
                self._reset_state()
            elif kind[first] == KIND_GAP:
                self.n_gaps += 1
                self._resync()
            sel = idx[a:b]
            if idx[b - 1] - idx[a] == b - 1 - a:
                sel = slice(int(idx[a]), int(idx[b - 1]) + 1)     # contiguous (the usual case): views
            k = b - a
            self._run(t_ns[sel], dth[sel], dv[sel], events, dst[1][m:m + k])
            dst[0][m:m + k] = t_ns[sel]                 # copies: never a view of the caller's buffers
            dst[2][m:m + k] = dv[sel]
            m += k
        self.n_samples += idx.size
        return m

    def _process_scalar(self, t_ns, dth, dv) -> PrimaryOutput:
        """Per-sample path for small calls (a node at 1 kHz): the same operations as :meth:`_run`."""
        events = []
        rows, outs = [], []
        dth, dv = np.ascontiguousarray(dth), np.ascontiguousarray(dv)   # one compiled signature
        clock, channels = self.clock, self.channels
        for i in range(t_ns.size):
            th_row = dth[i].tolist()
            dv_row = dv[i].tolist()
            t = int(t_ns[i])
            kind = classify_sample(t, th_row, dv_row, clock.t_last, self.gap_ns, self.jump_ns, self.counts)
            if kind == REJECTED:
                continue
            if kind == KIND_RESET:
                self.n_resets += 1
                self._reset_state()
            elif kind == KIND_GAP:
                self.n_gaps += 1
                self._resync()
            prev = clock.previous_stamp(t)
            o = channels.step(th_row, dv_row, (t - prev) * 1e-9, dth[i], dv[i])
            outs.append(o)
            mo.step_sample(self.motion, o[0], o[1], o[2], dv_row[0], dv_row[1], dv_row[2], self.bin_samples,
                           self._carrying)
            clock.t_last = t
            if t >= clock.next_epoch:
                self._close_epoch(t, channels.state(), events)
            rows.append(i)
        self.n_samples += len(rows)
        if len(rows) == t_ns.size:
            return PrimaryOutput(t_ns, np.array(outs), dv, events, 0)
        if rows:
            return PrimaryOutput(t_ns[rows], np.array(outs), dv[rows], events, t_ns.size - len(rows))
        return PrimaryOutput(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)), events, t_ns.size)

    def _run(self, t, dth, dv, events, out) -> None:
        """A clean run of accepted samples (no reset/gap inside except possibly at its first sample);
        the corrected increments are written to ``out`` (n, 3)."""
        clock, channels = self.clock, self.channels
        prev = clock.previous_stamp(int(t[0]))
        segs = clock.segments(t)
        starts = np.array([sg[0] for sg in segs], dtype=np.int64)
        ends = channels.run(t, dth, dv, starts, out)
        comp_seg = np.empty((1, 3))                     # compensation in force in each segment
        zero = np.zeros(1, np.int64)
        for s, (a0, b, closes) in enumerate(segs):
            comp_seg[0] = channels.compensation_rates
            # segment by segment: the corrected increments carry the attitude up to each epoch close
            channels.subtract_compensation(out[a0:b], t[a0:b], prev if a0 == 0 else int(t[a0 - 1]), zero,
                                           comp_seg)
            mo.step_rows(self.motion, out[a0:b], dv[a0:b], self.bin_samples, self._carrying,
                         self.compiled)
            clock.add(ends.sums[s])
            if closes:
                self._close_epoch(int(t[b - 1]), ends.state(s), events)
        clock.t_last = int(t[-1])

    def _close_epoch(self, t_end: int, state: tuple, events: list) -> None:
        """Close the epoch ending at stamp ``t_end`` (``state``: the channels' ``(y_clean, delta,
        degree)`` at that sample): stationarity, attitude, one drift-filter epoch per axis, the new
        compensation; appends a :class:`DriftEpoch` to ``events``."""
        clock, channels = self.clock, self.channels
        T = (t_end - clock.t_epoch_start) * 1e-9
        channels.drain_sums(clock.sums)
        sums = EpochSums.from_integers(clock.take_sums(), channels.q, T)
        y_clean, delta, degree = state
        angles = channels.smoothed_angles(sums, y_clean, delta)
        fix = self.attitude.take_fix(t_end)
        stationary = self.stationarity_test(sums, self.motion,
                                            fix.speed_mps if fix is not None else float('nan'))
        t_s = (t_end - clock.t0) * 1e-9
        # invariant_until_s > 0: the invariant is used only in that calibration window, then the
        # estimate is held (the free-run test of the drift estimate itself)
        until = self.config.drift.invariant_until_s
        usable = stationary and clock.clean and (until <= 0.0 or t_s <= until)
        om_b, b_sigma, q = self.attitude.epoch(sums, stationary, usable, self.motion[mo.Q:mo.Q + 4],
                                               [f.sigma for f in self.drift.filters], fix)
        self.motion[mo.Q:mo.Q + 4] = q
        mo.restart_bins(self.motion)
        variances = channels.angle_variances(sums, degree, self.config.drift.angle_noise_floor_rad)
        comp = channels.compensation_rates
        try:
            updated, drift, sigma = self.drift.epoch(t_s, T, angles, variances, usable, om_b.tolist(), comp,
                                                     b_sigma.tolist())
        finally:
            channels.set_compensation_rates(comp)
        self.stationary = stationary
        ds = np.array((drift, sigma))
        ev = DriftEpoch(t_end, ds[0], ds[1], stationary, updated, om_b,
                        np.array([f.compensation for f in self.drift.filters]))
        events.append(ev)
        self.last_event = ev
        self.n_epochs += 1
        clock.advance(t_end)

    # -- run-time changes ------------------------------------------------------------------------------
    def set_bypass(self, bypass: bool) -> None:
        """Switch smoothing off/on at run time (e.g. ``ros2 param set``).

        The output angle keeps a constant offset of at most one smoothing error across a switch (no
        jump accumulates); re-enabling restarts the windows (warm-up).
        """
        bypass = bool(bypass)
        if bypass == self.channels.bypass:
            return
        self.channels.set_bypass(bypass)
        self.config = replace(self.config, smoothing=replace(self.config.smoothing, bypass=bypass))

    def set_K_omega(self, K_omega: float) -> None:
        """Change the damping coefficient at run time (``ros2 param set``), between samples.

        The drift filters use it from the next epoch close on: the compensation already applied is
        kept (``0`` holds it: open loop from then on, the residual estimate grows instead), so the
        output does not jump. Kept over a reset.
        """
        k = float(K_omega)
        if not 0.0 <= k <= 1.0:
            raise ValueError(f'K_omega must lie in [0, 1], got {k!r}')
        self.config = replace(self.config, drift=replace(self.config.drift, K_omega=k))
        self.drift.set_K_omega(k)

    def add_attitude_fix(self, fix: AttitudeFix) -> None:
        """An attitude from outside (the secondary level, loop closed): the epoch closes at or after
        its stamp use the newest one that is not stale (:mod:`~limu_damping.core.primary.attitude`)."""
        self.attitude.add_fix(fix)

    def apply_external_drift(self, delta_drift_b) -> None:
        """Integrated mode: compensate an extra drift (rad/s, per axis) from the next sample on.

        The extra compensation is applied to the output only (:mod:`~limu_damping.core.primary.drift_bank`):
        the own drift filters and their estimate (/limu/drift) are the same as without the request.
        The total applied is :attr:`external_drift_b` (zero again after a reset).
        """
        d = np.asarray(delta_drift_b, dtype=float).reshape(3)
        self.channels.add_compensation(d)
        self.drift.add_external(d)

    def observe_drift(self, residual_b, sigma_b) -> np.ndarray:
        """Integrated mode, one drift estimate: the secondary level sees a drift ``residual_b`` (rad/s
        per axis, sigma ``sigma_b``) left in the corrected stream. Each axis' drift filter takes it
        as an observation of its residual drift (:meth:`DriftFilter.observe_drift`) and compensates
        what the damping asks for from the next sample on, inside its own compensation (its
        invariant sees it, so the two levels do not estimate the drift twice). Returns that
        compensation (rad/s per axis; zero for an axis the primary knows better)."""
        clock = self.clock
        elapsed_s = (0.0 if clock.t_last is None or clock.t_epoch_start is None
                     else max(0.0, (clock.t_last - clock.t_epoch_start) * 1e-9))
        dc = np.asarray(self.drift.observe(np.asarray(residual_b, float).reshape(3),
                                           np.asarray(sigma_b, float).reshape(3), elapsed_s))
        self.channels.add_compensation(dc)
        return dc

    # -- outputs and diagnostics ---------------------------------------------------------------------
    @property
    def external_drift_b(self) -> np.ndarray:
        """Total external drift compensation applied (rad/s per axis) since the last reset."""
        return self.drift.external.copy()

    @property
    def omega_axis_b(self) -> np.ndarray:
        """Earth rate in body axes (rad/s), nan until the attitude is known."""
        return self.attitude.omega_axis_b

    @property
    def n_spikes_since_reset(self) -> int:
        """Discordant samples replaced since the last reset (all axes)."""
        return self.channels.n_spikes_since_reset

    def smoothing_variance(self) -> np.ndarray:
        """Variance (rad^2) of one corrected increment per axis, for the output covariance."""
        return self.channels.smoothing_variance()

    def status(self) -> dict:
        """Diagnostics: degree, residual RMS, spikes, drift and sigma, stationary flag, rejections."""
        ch = self.channels.status()
        return {
            **ch,
            **self.drift.status(),
            'compensation_rad_s': self.channels.compensation_rates,
            'external_drift_rad_s': self.drift.external.tolist(),
            'stationary': self.stationary,
            **self.attitude.status(),
            'attitude_source': self.config.attitude.source,
            'not_stationary_epochs': dict(self.stationarity_test.counts),
            'smoothing_bypass': self.channels.bypass,
            'rejected': dict(self.counts),
            'resets': self.n_resets,
            'gaps': self.n_gaps,
            'samples': self.n_samples,
            'epochs': self.n_epochs,
        }
