"""LIMU + GPS simulator: chunked, deterministic generation of IMU samples, GPS fixes and truth.

``Simulator(config)`` takes the :class:`~limu_damping.params.simulator.SimulatorConfig` of
:func:`limu_damping.params.simulator.simulator_config` (docs/algorithms.md, Simulator). ``next_chunk(n)``
returns the next ``n`` IMU samples with the truth and GPS fixes that fall in them; ``simulate_all(config)``
returns the whole run at once.

Determinism: one ``numpy.random.SeedSequence(seed)`` is spawned into one Generator per noise source
(:data:`NOISE_SOURCES`, in a fixed order; new sources are only ever appended). Generation runs
internally in fixed blocks of ``block_samples`` aligned to the global sample index and is buffered,
so every sample is computed by exactly the same operations on arrays of exactly the same shape
whatever chunk sizes the caller asks for: chunked output equals one-shot output bit for bit (even if
a numpy kernel were to depend on the array length).

Time grid: sample ``k = 1 .. n_samples`` has stamp ``t_ns = k * dt_ns`` and covers
``(t_{k-1}, t_k]``. Truth is reported on the samples with ``k % (imu_rate / truth_rate) == 0`` and
GPS fixes are taken on the samples with ``k % (imu_rate / gps_rate) == 0`` (outages dropped).
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from scipy.spatial.transform import Rotation

from limu_damping.core.common import earth
from limu_damping.core.sim import gps_model as gps_mod
from limu_damping.core.sim import imu_model as imu_mod
from limu_damping.core.sim.trajectory import make_trajectory
from limu_damping.params.simulator import SimulatorConfig, simulator_config

__all__ = ['ImuSamples', 'Truth', 'FullTruth', 'SimChunk', 'Simulator', 'simulate_all',
           'NOISE_SOURCES', 'concat']

NOISE_SOURCES = ('trajectory',) + imu_mod.NOISE_SOURCES + gps_mod.NOISE_SOURCES


@dataclass
class ImuSamples:
    """IMU output: ``t_ns`` (n,) int64 end stamps; ``dtheta_b`` (n, 3) rad; ``dv_b`` (n, 3) m/s."""

    t_ns: np.ndarray
    dtheta_b: np.ndarray
    dv_b: np.ndarray


@dataclass
class Truth:
    """Truth at the truth rate (all at the stamps ``t_ns``).

    ``lla`` (rad, rad, m), ``vel_n`` (m/s ENU), ``quat_nb`` (xyzw), ``angle_b`` (integral of the true
    omega_ib_b since the start, rad), ``gyro_drift_b`` (rad/s), ``accel_bias_b`` (m/s^2),
    ``stationary`` (bool: the sample ending at ``t_ns`` had the body at rest on the Earth).
    """

    t_ns: np.ndarray
    lla: np.ndarray
    vel_n: np.ndarray
    quat_nb: np.ndarray
    angle_b: np.ndarray
    gyro_drift_b: np.ndarray
    accel_bias_b: np.ndarray
    stationary: np.ndarray


@dataclass
class FullTruth:
    """Truth at the IMU rate: the error-free increments and the error terms of every sample."""

    t_ns: np.ndarray
    dtheta_b: np.ndarray
    dv_b: np.ndarray
    angle_b: np.ndarray
    gyro_drift_b: np.ndarray
    accel_bias_b: np.ndarray
    stationary: np.ndarray


@dataclass
class SimChunk:
    """One chunk: ``imu`` (ImuSamples), ``truth`` (Truth), ``gps`` (GpsFixes), ``full`` (FullTruth or
    None unless the Simulator was built with ``full_rate_truth=True``)."""

    imu: ImuSamples
    truth: Truth
    gps: gps_mod.GpsFixes
    full: FullTruth | None = None


def concat(items):
    """Concatenate dataclasses of arrays field by field (``SimChunk`` recursively)."""
    items = list(items)
    first = items[0]
    if isinstance(first, SimChunk):
        full = None if first.full is None else concat([c.full for c in items])
        return SimChunk(concat([c.imu for c in items]), concat([c.truth for c in items]),
                        concat([c.gps for c in items]), full)
    return type(first)(**{f.name: np.concatenate([getattr(c, f.name) for c in items])
                          for f in fields(first)})


def _slice(obj, sl):
    return type(obj)(**{f.name: getattr(obj, f.name)[sl] for f in fields(obj)})


def _decimation(rate_hz: float, imu_rate_hz: float, name: str) -> int:
    ratio = imu_rate_hz / rate_hz
    d = int(round(ratio))
    if d < 1 or abs(ratio - d) > 1e-9 * ratio:
        raise ValueError(f'{name} = {rate_hz} must divide imu_rate_hz = {imu_rate_hz}')
    return d


class Simulator:
    """Chunked LIMU/GPS/truth generator (see the module docstring).

    Parameters
    ----------
    config : SimulatorConfig, optional
        From :func:`limu_damping.params.simulator.simulator_config`; None: its defaults.
    full_rate_truth : bool
        Also return :class:`FullTruth` (true increments and errors of every sample) in each chunk.
    block_samples : int
        Internal generation block (memory/speed trade-off; part of the deterministic recipe, so
        keep the default when comparing runs).

    Attributes
    ----------
    config, duration_s, imu_rate_hz, lla0, dt_ns, n_samples, truth_rate_hz, gps_rate_hz
    """

    def __init__(self, config: SimulatorConfig | None = None, full_rate_truth: bool = False,
                 block_samples: int = 20000):
        self.config = config if config is not None else simulator_config()
        c = self.config
        self.imu_rate_hz = float(c.imu_rate_hz)
        dt_ns = 1e9 / self.imu_rate_hz
        if abs(dt_ns - round(dt_ns)) > 1e-6:
            raise ValueError(f'imu_rate_hz = {self.imu_rate_hz} does not give an integer ns period')
        self.dt_ns = int(round(dt_ns))
        self.dt = self.dt_ns * 1e-9
        self.duration_s = float(c.duration_s)
        self.n_samples = int(round(self.duration_s * self.imu_rate_hz))
        self.lla0 = np.asarray(c.lla0, dtype=float).copy()
        self.truth_rate_hz = float(c.truth_rate_hz)
        self.gps_rate_hz = float(c.gps.rate_hz)
        self.gps_enabled = bool(c.gps.enabled)
        self._d_truth = _decimation(self.truth_rate_hz, self.imu_rate_hz, 'truth_rate_hz')
        self._d_gps = _decimation(self.gps_rate_hz, self.imu_rate_hz, 'gps_rate_hz')
        self.full_rate_truth = bool(full_rate_truth)
        self.block = int(block_samples)
        seqs = np.random.SeedSequence(int(c.seed)).spawn(len(NOISE_SOURCES))
        rngs = {name: np.random.Generator(np.random.PCG64(s)) for name, s in zip(NOISE_SOURCES, seqs)}
        self.trajectory = make_trajectory(c.trajectory, c.lla0, c.imu_rate_hz, c.duration_s,
                                          rngs['trajectory'])
        self.imu = imu_mod.ImuModel(c.gyro, c.accel, rngs, self.dt)
        self.gps = gps_mod.GpsModel(c.gps, rngs)
        self._generated = 0
        self._delivered = 0
        self._pending: SimChunk | None = None

    # -- public ---------------------------------------------------------------------------------
    @property
    def samples_done(self) -> int:
        """IMU samples handed out so far."""
        return self._delivered

    @property
    def finished(self) -> bool:
        return self._delivered >= self.n_samples

    def initial_state(self):
        """True ``(lla, vel_n, quat_nb)`` at ``t = 0``."""
        return self.trajectory.initial_state()

    def imu_noise_variances(self):
        """Nominal per-axis variances (gyro rate (rad/s)^2, specific force (m/s^2)^2) of one sample."""
        return self.imu.noise_variances()

    def next_chunk(self, n_samples: int) -> SimChunk | None:
        """The next ``n_samples`` IMU samples (fewer at the end of the run), or None when finished."""
        n = min(int(n_samples), self.n_samples - self._delivered)
        if n <= 0:
            return None
        parts = [] if self._pending is None else [self._pending]
        have = 0 if self._pending is None else self._pending.imu.t_ns.shape[0]
        while have < n:
            block = self._generate_block()
            parts.append(block)
            have += block.imu.t_ns.shape[0]
        buf = parts[0] if len(parts) == 1 else concat(parts)
        out, self._pending = self._split(buf, n)
        self._delivered += n
        return out

    # -- internals ----------------------------------------------------------------------------
    def _split(self, buf: SimChunk, n: int):
        total = buf.imu.t_ns.shape[0]
        if n >= total:
            return buf, None
        cut = buf.imu.t_ns[n - 1]

        def split(obj):
            i = int(np.searchsorted(obj.t_ns, cut, side='right'))
            return _slice(obj, slice(0, i)), _slice(obj, slice(i, None))

        imu = (_slice(buf.imu, slice(0, n)), _slice(buf.imu, slice(n, None)))
        truth, gps = split(buf.truth), split(buf.gps)
        full = (None, None) if buf.full is None else (_slice(buf.full, slice(0, n)),
                                                       _slice(buf.full, slice(n, None)))
        return (SimChunk(imu[0], truth[0], gps[0], full[0]),
                SimChunk(imu[1], truth[1], gps[1], full[1]))

    def _generate_block(self) -> SimChunk:
        n = min(self.block, self.n_samples - self._generated)
        tr = self.trajectory.next(n)
        t_ns = tr.k * self.dt_ns
        out = self.imu.apply(tr.t, tr.dtheta_b, tr.dv_b)
        self._generated += n
        sel = tr.k % self._d_truth == 0
        truth = Truth(t_ns=t_ns[sel], lla=tr.lla[sel], vel_n=tr.vel_n[sel], quat_nb=tr.quat_nb[sel],
                      angle_b=tr.angle_b[sel], gyro_drift_b=out.gyro_drift_b[sel],
                      accel_bias_b=out.accel_bias_b[sel], stationary=tr.stationary[sel])
        g = tr.k % self._d_gps == 0
        if self.gps_enabled and np.any(g):
            quat = tr.quat_nb[g]
            omega_eb_b = (tr.dtheta_b[g] / self.dt
                          - Rotation.from_quat(quat).inv().apply(earth.omega_ie_n(tr.lla[g, 0])))
            gps = self.gps.measure(t_ns[g], tr.lla[g], tr.vel_n[g], quat, omega_eb_b)
        else:
            gps = gps_mod.GpsFixes.empty()
        full = None
        if self.full_rate_truth:
            full = FullTruth(t_ns=t_ns, dtheta_b=tr.dtheta_b, dv_b=tr.dv_b, angle_b=tr.angle_b,
                             gyro_drift_b=out.gyro_drift_b, accel_bias_b=out.accel_bias_b,
                             stationary=tr.stationary)
        return SimChunk(ImuSamples(t_ns=t_ns, dtheta_b=out.dtheta_b, dv_b=out.dv_b), truth, gps, full)


def simulate_all(config: SimulatorConfig | None = None, full_rate_truth: bool = False) -> SimChunk:
    """The whole run as one :class:`SimChunk` (equal to the concatenation of any chunking)."""
    sim = Simulator(config, full_rate_truth=full_rate_truth)
    chunk = sim.next_chunk(sim.n_samples)
    if chunk is None:
        raise ValueError('duration_s gives no IMU sample')
    return chunk
