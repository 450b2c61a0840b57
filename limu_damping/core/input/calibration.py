"""Known constant sensor errors removed from the input: per-axis bias and scale factor.

A user who has calibrated the IMU (or read the numbers off its test report) states them as
parameters; the node that reads the raw stream corrects every sample before processing it::

    omega_c = (omega_m - b_g) / (1 + s_g),    f_c = (f_m - b_a) / (1 + s_a)

per body axis (FLU). With every term zero the samples pass unchanged (the same arrays, no arithmetic),
so an uncalibrated run is bit-identical to one without this step.
"""
from __future__ import annotations

import numpy as np

__all__ = ['KnownCalibration']


class KnownCalibration:
    """Per-axis bias and scale-factor correction of rates (rad/s) and specific forces (m/s^2).

    Parameters
    ----------
    gyro_bias_b_rad_s, accel_bias_b_mps2 : (3,) float
        Constant biases along body x, y, z, in the units of the measurement.
    gyro_scale_factor_b, accel_scale_factor_b : (3,) float
        Relative scale-factor errors (measured = true * (1 + s) + bias).
    """

    #: the keys of an input-path config (:func:`limu_damping.params.input_health.to_core`) it takes
    CONFIG_KEYS = ('gyro_bias_b_rad_s', 'gyro_scale_factor_b', 'accel_bias_b_mps2',
                   'accel_scale_factor_b')

    def __init__(self, gyro_bias_b_rad_s=(0.0, 0.0, 0.0), gyro_scale_factor_b=(0.0, 0.0, 0.0),
                 accel_bias_b_mps2=(0.0, 0.0, 0.0), accel_scale_factor_b=(0.0, 0.0, 0.0)):
        self.gyro_bias_b = np.asarray(gyro_bias_b_rad_s, float).reshape(3)
        self.gyro_gain_b = 1.0 + np.asarray(gyro_scale_factor_b, float).reshape(3)
        self.accel_bias_b = np.asarray(accel_bias_b_mps2, float).reshape(3)
        self.accel_gain_b = 1.0 + np.asarray(accel_scale_factor_b, float).reshape(3)
        if np.any(self.gyro_gain_b <= 0.0) or np.any(self.accel_gain_b <= 0.0):
            raise ValueError('a scale-factor error must be > -1 (a gain above zero)')
        self.gyro_identity = not (self.gyro_bias_b.any() or (self.gyro_gain_b != 1.0).any())
        self.accel_identity = not (self.accel_bias_b.any() or (self.accel_gain_b != 1.0).any())

    @property
    def identity(self) -> bool:
        """True when nothing is corrected."""
        return self.gyro_identity and self.accel_identity

    def apply(self, rate_b, accel_b):
        """``(rate_c, accel_c)`` for ``(n, 3)`` or ``(3,)`` inputs (the inputs themselves where the
        correction is the identity)."""
        if not self.gyro_identity:
            rate_b = (np.asarray(rate_b, float) - self.gyro_bias_b) / self.gyro_gain_b
        if not self.accel_identity:
            accel_b = (np.asarray(accel_b, float) - self.accel_bias_b) / self.accel_gain_b
        return rate_b, accel_b
