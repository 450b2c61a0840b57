"""The attitude the primary level projects the Earth rate with (docs/algorithms.md, Stationarity and the
Earth-rate invariant).

Either a known bench orientation (parameters) or a coarse self-alignment: levelling and gyrocompassing
on the sums of the first stationary epochs. With self-alignment a horizontal gyro drift ``d`` tilts the
estimated heading by ~``d / (Omega cos lat)`` and is absorbed into it.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from limu_damping.core.common import earth
from limu_damping.core.common.attitude import triad
from limu_damping.core.primary.epoch_sums import EpochSums
from limu_damping.params.primary import AttitudeConfig

__all__ = ['AttitudeSource', 'bench_C_nb', 'coarse_alignment']


def bench_C_nb(heading: float, roll: float, pitch: float) -> np.ndarray:
    """``C_nb`` (ENU <- FLU) of a bench with heading (clockwise from North), roll and pitch (rad)."""
    yaw = np.pi / 2 - heading
    return Rotation.from_euler('ZYX', [yaw, pitch, roll]).as_matrix()


def coarse_alignment(f_b: np.ndarray, omega_b: np.ndarray, lat: float) -> np.ndarray:
    """``C_nb`` from mean specific force and rate on a stationary base (levelling + gyrocompassing).

    The specific force is matched exactly (levelling); the Earth rate fixes heading (TRIAD).
    """
    g = earth.gravity_magnitude(lat, 0.0)
    return triad(np.array([0.0, 0.0, g]), earth.omega_ie_n(lat), f_b, omega_b)


class AttitudeSource:
    """``C_nb`` and the Earth rate on the body axes, from the bench parameters or a self-alignment.

    Parameters
    ----------
    attitude : AttitudeConfig
    latitude_rad : float
        Site latitude.
    """

    def __init__(self, attitude: AttitudeConfig, latitude_rad: float):
        self.config = attitude
        self.latitude_rad = float(latitude_rad)
        self.omega_ie_n = earth.omega_ie_n(latitude_rad)
        self.C_nb = None
        self._omega_axis = None          # C_nb^T omega_ie^n, cached once the attitude is known
        if attitude.source == 'parameters':
            self.C_nb = bench_C_nb(attitude.bench_heading_rad, attitude.bench_roll_rad,
                                   attitude.bench_pitch_rad)
        self.reset()

    def reset(self) -> None:
        """A new run: a self-alignment starts over (a known bench stays known)."""
        if self.config.source == 'self_alignment':
            self.C_nb = None
            self._omega_axis = None
            self._align = [0.0, np.zeros(3), np.zeros(3)]      # time, sum dtheta, sum dv

    @property
    def known(self) -> bool:
        return self.C_nb is not None

    @property
    def omega_axis_b(self) -> np.ndarray:
        """Earth rate in body axes (rad/s), nan until the attitude is known."""
        if self.C_nb is None:
            return np.full(3, np.nan)
        return self.C_nb.T @ self.omega_ie_n

    def epoch(self, sums: EpochSums, usable: bool) -> np.ndarray:
        """One closed epoch (``usable``: stationary, clean, in the invariant window): the alignment
        averages it while the attitude is unknown; returns the Earth rate on the body axes."""
        if self.config.source == 'self_alignment' and self.C_nb is None:
            if usable:
                al = self._align
                al[0] += sums.duration_s
                al[1] = al[1] + np.array(sums.dtheta_rad)
                al[2] = al[2] + np.array(sums.dv_mps)
                if al[0] >= self.config.alignment_s:
                    Ta = al[0]
                    self.C_nb = coarse_alignment(al[2] / Ta, al[1] / Ta, self.latitude_rad)
            else:
                self._align = [0.0, np.zeros(3), np.zeros(3)]
        om_b = self._omega_axis if self._omega_axis is not None else self.omega_axis_b
        if self.C_nb is not None:
            self._omega_axis = om_b
        return om_b
