"""The exact sums the primary channels keep over each epoch, and what an epoch's sums say.

Every accepted sample adds to ``N_SUMS`` int64 sums in fixed-point units, so the sums -- and every
figure of an epoch -- do not depend on how the input was split into calls (integer addition is exact
and order-free). The layout, shared by the compiled loops
(:mod:`limu_damping.core.primary.channel_kernels`) and the Python reference
(:mod:`limu_damping.core.primary.channels`):

============  =========================================================================
index         sum over the epoch's samples
============  =========================================================================
``COUNTS+a``  angle counts of axis ``a`` (units of the angle quantum)
``FRAC+a``    sub-quantum remainder of axis ``a``, units of ``FRAC_Q`` rad
``DV+a``      velocity increment of axis ``a``, units of ``DV_Q`` m/s
``DV2``       squared velocity increment, units of ``DV2_Q`` (m/s)^2
``RES2+a``    squared one-step smoothing residual of axis ``a``, counts^2 * ``RES2_SCALE``
``WARM``      samples with warm smoothing windows
``SAMPLES``   samples
============  =========================================================================

The compiled loops read these constants at compile time: an edit here is an edit of them (see
:data:`limu_damping.core.primary.channel_kernels.DEPENDENCIES_SHA256`).
"""
from __future__ import annotations

from typing import NamedTuple

COUNTS, FRAC, DV, DV2, RES2, WARM, SAMPLES = 0, 3, 6, 9, 10, 13, 14
N_SUMS = 15

# fixed-point units: sub-quantum remainder (rad), velocity increment (m/s), its square, squared
# one-step residual (counts^2)
FRAC_Q = 1e-15
DV_Q = 1e-9
DV2_Q = 1e-15
RES2_SCALE = 2.0 ** 16


class EpochSums(NamedTuple):
    """One closed epoch in physical units, from its integer sums ``E`` and the angle quantum ``q``.

    Per axis: ``dtheta_rad`` (the raw angle over the epoch), ``dv_mps``, ``frac_units`` (the
    sub-quantum remainder, units of ``FRAC_Q``) and ``res2_counts2`` (the sum of squared one-step
    residuals); ``dv2_m2ps2`` is the sum of squared velocity increments. (A named tuple: built once
    per epoch on the processing path, cheaply.)
    """

    duration_s: float
    n_samples: int
    n_warm: int
    dtheta_rad: tuple
    dv_mps: tuple
    dv2_m2ps2: float
    frac_units: tuple
    res2_counts2: tuple

    @classmethod
    def from_integers(cls, E: list, q: float, duration_s: float) -> 'EpochSums':
        return cls(duration_s, E[SAMPLES], E[WARM],
                   (q * E[COUNTS] + E[FRAC] * FRAC_Q, q * E[COUNTS + 1] + E[FRAC + 1] * FRAC_Q,
                    q * E[COUNTS + 2] + E[FRAC + 2] * FRAC_Q),
                   (E[DV] * DV_Q, E[DV + 1] * DV_Q, E[DV + 2] * DV_Q),
                   E[DV2] * DV2_Q,
                   (E[FRAC], E[FRAC + 1], E[FRAC + 2]),
                   (E[RES2] / RES2_SCALE, E[RES2 + 1] / RES2_SCALE, E[RES2 + 2] / RES2_SCALE))
