"""Laser-gyro (RLG) and accelerometer error models applied to true increments, chunk by chunk.

Gyro channel (per body axis, sample ``k`` covering ``(t_{k-1}, t_k]``)::

    drift_k   = b_on + b_gm(t_k) + b_warm exp(-t_k / tau_warm)                     (rad/s, the truth)
    dth_k     = M_g dtheta_true_k + drift_k dt + N sqrt(dt) w_k                    (w ~ N(0, 1))
    Theta_k   = sum_{j<=k} dth_j  (+ ripple A sign(sin(2 pi f t_k + 0.7)), which does not accumulate)
    count_k   = floor(Theta_k / Delta + u_k)                                      (integer pulses)
    output_k  = Delta (count_k - count_{k-1})

``M_g = I + diag(scale factors) + off-diagonal misalignment``. The quantizer acts on the accumulated
angle, never on the rate, so ``Delta * count_k - Theta_k`` stays in ``(-Delta, Delta)`` for ever (plus
the ripple amplitude when the ripple is on): the quantization error never accumulates.

``u_k`` is i.i.d. uniform on [0, 1) when the dithered (alternating-bias) readout randomizes it; it is
the constant ``readout_offset`` otherwise. With random ``u`` the readout error ``e_k`` is zero-mean
and white with variance ``f (1 - f) Delta^2`` for fractional part ``f`` of ``Theta/Delta``, i.e.
``Delta^2 / 6`` on average: the Allan quantization coefficient is ``Q = Delta / sqrt(6)``
(``sigma_A(tau) = sqrt(3) Q / tau``). With constant ``u`` the error is a deterministic sawtooth of
``Theta`` (variance ``Delta^2 / 12`` but strongly correlated in time, not white).

``b_gm`` is first-order Gauss-Markov, discretised exactly (``phi = exp(-dt/tau)``, driving sigma
``sigma sqrt(1 - phi^2)``), started from its stationary distribution.

Accelerometer channel::

    bias_k = b_on + b_gm(t_k);   dv_k = M_a dv_true_k + bias_k dt + VRW sqrt(dt) w_k

Every noise source has its own :class:`numpy.random.Generator` (the caller spawns them from one
``SeedSequence``) and draws the same stream whatever the chunk size, so chunking does not change the
numbers.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from limu_damping.params.simulator import AccelConfig, GyroConfig

__all__ = ['ImuOutput', 'GaussMarkov', 'ImuModel', 'misalignment_matrix', 'quantize_accumulated',
           'NOISE_SOURCES']

# Order in which ImuModel consumes the generators it is given (one per independent source).
NOISE_SOURCES = ('gyro_turn_on', 'gyro_gm', 'gyro_arw', 'gyro_readout', 'accel_turn_on',
                 'accel_gm', 'accel_vrw')


@dataclass
class ImuOutput:
    """Sensor output and error truth for one chunk.

    Attributes
    ----------
    dtheta_b : ndarray (n, 3)
        Quantized angle increments, rad (integer multiples of the pulse weight).
    dv_b : ndarray (n, 3)
        Velocity increments, m/s.
    gyro_drift_b : ndarray (n, 3)
        True instantaneous gyro drift (turn-on + Gauss-Markov + warm-up) used for each sample, rad/s.
    accel_bias_b : ndarray (n, 3)
        True accelerometer bias (turn-on + Gauss-Markov) used for each sample, m/s^2.
    theta_cont_b : ndarray (n, 3)
        Accumulated continuous (unquantized, ripple-free) gyro angle ``Theta_k``, rad.
    count_b : ndarray (n, 3) int64
        Accumulated pulse count; ``Delta * count_b`` is the quantized accumulated angle.
    """

    dtheta_b: np.ndarray
    dv_b: np.ndarray
    gyro_drift_b: np.ndarray
    accel_bias_b: np.ndarray
    theta_cont_b: np.ndarray
    count_b: np.ndarray


def misalignment_matrix(scale_factor, misalignment):
    """``I + diag(scale_factor) + off-diagonal`` terms.

    Parameters
    ----------
    scale_factor : array_like (3,)
        Relative scale-factor errors (dimensionless).
    misalignment : array_like (6,)
        Small angles (rad) in the order ``xy, xz, yx, yz, zx, zy``: element ``ij`` is the sensitivity
        of sensor axis ``i`` to rate about body axis ``j``.
    """
    m = np.eye(3) + np.diag(np.asarray(scale_factor, dtype=float))
    xy, xz, yx, yz, zx, zy = np.asarray(misalignment, dtype=float)
    m[0, 1], m[0, 2], m[1, 0], m[1, 2], m[2, 0], m[2, 1] = xy, xz, yx, yz, zx, zy
    return m


def quantize_accumulated(theta, pulse, u):
    """Pulse count ``floor(theta / pulse + u)`` as int64 (the readout of an accumulated angle)."""
    return np.floor(theta / pulse + u).astype(np.int64)


class GaussMarkov:
    """Vector first-order Gauss-Markov process with exact discretisation, generated in chunks.

    Parameters
    ----------
    rng : numpy.random.Generator
        Its own generator; the first draw sets the stationary initial state.
    sigma : array_like (m,) or float
        Stationary standard deviation per component (0 disables it).
    tau : float
        Correlation time, s (> 0).
    dt : float
        Sample interval, s.
    dim : int
        Number of components.
    """

    def __init__(self, rng: np.random.Generator, sigma, tau: float, dt: float, dim: int = 3):
        if not tau > 0:
            raise ValueError(f'Gauss-Markov tau must be > 0, got {tau!r}')
        self.rng = rng
        self.sigma = np.broadcast_to(np.asarray(sigma, dtype=float), (dim,)).copy()
        self.phi = float(np.exp(-dt / tau))
        self.drive = self.sigma * np.sqrt(1.0 - self.phi ** 2)
        self.x = self.sigma * rng.standard_normal(dim)      # x_0, stationary
        self.dim = dim

    def next(self, n: int) -> np.ndarray:
        """The next ``n`` states ``x_1 .. x_n`` (n, dim)."""
        w = self.rng.standard_normal((int(n), self.dim))
        if n == 0:
            return w
        # x_k = phi x_{k-1} + drive w_k: the recursion runs in C (lfilter), state carried in zi
        y, _ = lfilter([1.0], [1.0, -self.phi], w * self.drive, axis=0, zi=(self.phi * self.x)[None])
        self.x = y[-1].copy()
        return y


class ImuModel:
    """Stateful RLG + accelerometer error model (see the module docstring).

    Parameters
    ----------
    gyro : GyroConfig
    accel : AccelConfig
    rngs : dict[str, numpy.random.Generator]
        One generator per name in :data:`NOISE_SOURCES`.
    dt : float
        Sample interval, s.
    """

    def __init__(self, gyro: GyroConfig, accel: AccelConfig, rngs: dict, dt: float):
        self.dt = float(dt)
        self.pulse = float(gyro.pulse_weight_rad)
        if not self.pulse > 0:
            raise ValueError('gyro pulse weight must be > 0')
        self.m_g = misalignment_matrix(gyro.scale_factor, gyro.misalignment_rad)
        self.m_a = misalignment_matrix(accel.scale_factor, accel.misalignment_rad)
        self.gyro_turn_on_b = self._turn_on(rngs['gyro_turn_on'], gyro.turn_on_range_rad_s,
                                            gyro.turn_on_b_rad_s)
        # warm-up amplitude per axis: given magnitude, random sign (drawn after the turn-on values)
        signs = rngs['gyro_turn_on'].choice([-1.0, 1.0], size=3)
        self.gyro_warmup_b = signs * float(gyro.warmup_rad_s)
        self.gyro_warmup_tau = float(gyro.warmup_tau_s)
        self.gyro_gm = GaussMarkov(rngs['gyro_gm'], gyro.gm_sigma_rad_s, gyro.gm_tau_s, self.dt)
        self.arw_step = float(gyro.arw_rad_sqrt_s) * np.sqrt(self.dt)
        self.rng_arw = rngs['gyro_arw']
        self.rng_readout = rngs['gyro_readout']
        self.random_readout = bool(gyro.random_readout)
        self.readout_offset = float(gyro.readout_offset)
        self.ripple_rad = float(gyro.ripple_rad)
        self.ripple_hz = float(gyro.ripple_hz)
        b = accel.turn_on_bias_mps2
        self.accel_turn_on_b = self._turn_on(rngs['accel_turn_on'], (b, b), None)
        self.accel_gm = GaussMarkov(rngs['accel_gm'], accel.gm_sigma_mps2, accel.gm_tau_s, self.dt)
        self.vrw_step = float(accel.vrw_mps_sqrt_s) * np.sqrt(self.dt)
        self.rng_vrw = rngs['accel_vrw']
        self._theta = np.zeros(3)                 # accumulated continuous angle, carried
        self._count = np.zeros(3, dtype=np.int64)  # Theta_0 = 0 reads 0 pulses for any u in [0, 1)

    @staticmethod
    def _turn_on(rng, mag_range, explicit):
        """Per-axis constant: magnitude uniform in ``mag_range`` with random sign, or ``explicit``."""
        lo, hi = (float(v) for v in mag_range)
        mag = rng.uniform(lo, hi, size=3)
        sign = rng.choice([-1.0, 1.0], size=3)
        if explicit is not None:
            return np.asarray(explicit, dtype=float).copy()
        return mag * sign

    def gyro_drift(self, t, gm):
        """Total true drift at end times ``t`` (n,) given the Gauss-Markov states ``gm`` (n, 3)."""
        drift = self.gyro_turn_on_b[None, :] + gm
        if np.any(self.gyro_warmup_b != 0.0):
            drift = drift + self.gyro_warmup_b[None, :] * np.exp(-t / self.gyro_warmup_tau)[:, None]
        return drift

    def apply(self, t, dtheta_true_b, dv_true_b) -> ImuOutput:
        """Corrupt the true increments of the next ``n`` samples (end times ``t`` (n,), s)."""
        t = np.asarray(t, dtype=float)
        n = t.shape[0]
        drift = self.gyro_drift(t, self.gyro_gm.next(n))
        dth = (dtheta_true_b @ self.m_g.T + drift * self.dt
               + self.arw_step * self.rng_arw.standard_normal((n, 3)))
        theta = np.cumsum(np.concatenate([self._theta[None], dth]), axis=0)[1:]
        if self.random_readout:
            u = self.rng_readout.random((n, 3))
        else:
            u = self.readout_offset
        theta_read = theta
        if self.ripple_rad != 0.0:
            sq = np.sign(np.sin(2.0 * np.pi * self.ripple_hz * t + 0.7))
            theta_read = theta + self.ripple_rad * sq[:, None]
        count = quantize_accumulated(theta_read, self.pulse, u)
        dcount = np.diff(np.concatenate([self._count[None], count]), axis=0)
        if n:
            self._theta = theta[-1].copy()
            self._count = count[-1].copy()
        bias = self.accel_turn_on_b[None, :] + self.accel_gm.next(n)
        dv = (dv_true_b @ self.m_a.T + bias * self.dt
              + self.vrw_step * self.rng_vrw.standard_normal((n, 3)))
        return ImuOutput(dtheta_b=self.pulse * dcount, dv_b=dv, gyro_drift_b=drift,
                         accel_bias_b=bias, theta_cont_b=theta, count_b=count)

    def noise_variances(self):
        """Nominal per-axis variances of a sample's average rate and specific force.

        Returns ``(gyro_rate_var, accel_var)`` in (rad/s)^2 and (m/s^2)^2: ARW plus readout
        quantization (``2 Delta^2/6`` for a difference of two readouts with random ``u``, ``Delta^2/6``
        otherwise as a rough figure) for the gyro, VRW for the accelerometer -- for REP-145
        covariances in messages.
        """
        q_var = (2.0 if self.random_readout else 1.0) * self.pulse ** 2 / 6.0
        gyro = (self.arw_step ** 2 + q_var) / self.dt ** 2
        accel = self.vrw_step ** 2 / self.dt ** 2
        return gyro, accel
