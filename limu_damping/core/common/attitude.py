"""Attitude from two vector pairs, the first matched exactly (TRIAD).

``C_nb`` maps the body-frame pair ``(primary_b, secondary_b)`` onto the navigation-frame pair
``(primary_n, secondary_n)`` so that ``C_nb primary_b`` is parallel to ``primary_n`` exactly and the
secondary pair fixes the one remaining degree of freedom, the rotation about the primary vector.
This is the Wahba solution with an infinite weight on the primary pair (scipy's
``Rotation.align_vectors(..., weights=[inf, 1])``, which needs scipy >= 1.12); TRIAD needs only
cross products, so it runs on Ubuntu 24.04's scipy 1.11 as well. Levelling with gravity as the
primary and the Earth rate as the secondary vector is stationary alignment (gyrocompassing).
"""
from __future__ import annotations

import numpy as np

__all__ = ['triad']


def _triad_frame(primary: np.ndarray, secondary: np.ndarray) -> np.ndarray:
    """Orthonormal columns: the primary direction, the normal of the pair, their cross product."""
    t1 = primary / np.linalg.norm(primary)
    normal = np.cross(primary, secondary)
    size = np.linalg.norm(normal)
    if not size > 0.0:
        raise ValueError('the primary and secondary vectors are parallel: no attitude from them')
    t2 = normal / size
    return np.column_stack([t1, t2, np.cross(t1, t2)])


def triad(primary_n, secondary_n, primary_b, secondary_b) -> np.ndarray:
    """``C_nb`` (3, 3) with ``C_nb primary_b`` parallel to ``primary_n``; see the module docstring.

    Raises
    ------
    ValueError
        The primary and secondary vectors of either frame are parallel (or one of them is zero).
    """
    frame_n = _triad_frame(np.asarray(primary_n, np.float64), np.asarray(secondary_n, np.float64))
    frame_b = _triad_frame(np.asarray(primary_b, np.float64), np.asarray(secondary_b, np.float64))
    return frame_n @ frame_b.T
