"""Frame conventions at the data edge: FRD/NED (aerospace, KF-GINS, pyins) to FLU/ENU (ours).

The package computes in n = ENU and b = FLU (REP-103; :mod:`limu_damping.core.common.earth`). Data
from elsewhere often comes in body FRD (forward-right-down) and navigation NED. This module is the
one place that converts between the two, so no reader or writer carries its own sign rule:

* body vectors: ``v_flu = D v_frd`` with ``D = diag(1, -1, -1)``;
* navigation vectors: ``v_enu = T v_ned``, ``T`` swapping the first two axes, negating the third;
* attitude ``C_nb`` (body to navigation): ``C_enu_flu = T C_ned_frd D``;
* Euler angles, intrinsic Z-Y-X (``C_nb = Rz(yaw) Ry(pitch) Rx(roll)``) in either frame pair: in
  NED/FRD yaw is the heading clockwise from North and pitch is positive nose up; in ENU/FLU yaw is
  about Up from East and pitch positive nose down (REP-103's y axis points left).

Both matrices are signed permutations, so every conversion is exact in floating point (a round trip
FLU -> FRD -> FLU returns the same bits).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ['BODY_FRAMES', 'NAV_FRAMES', 'FRD_TO_FLU', 'NED_TO_ENU', 'body_to_flu', 'flu_to_body',
           'nav_to_enu', 'enu_to_nav', 'quat_nb_from_euler', 'euler_from_quat_nb', 'check_frame']

BODY_FRAMES = ('FLU', 'FRD')
NAV_FRAMES = ('ENU', 'NED')

#: v_flu = FRD_TO_FLU @ v_frd (its own inverse).
FRD_TO_FLU = np.diag([1.0, -1.0, -1.0])
#: v_enu = NED_TO_ENU @ v_ned (its own inverse).
NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def check_frame(frame: str, kind: str) -> str:
    """``frame`` upper-cased if it is a known ``kind`` ('body' or 'nav') frame, else ValueError."""
    known = BODY_FRAMES if kind == 'body' else NAV_FRAMES
    name = str(frame).strip().upper()
    if name not in known:
        raise ValueError(f'unknown {kind} frame {frame!r} (known: {", ".join(known)})')
    return name


def _signed_permutation(v, matrix) -> np.ndarray:
    # a signed permutation applied by indexing and negation: exact, unlike a matrix product
    v = np.asarray(v, dtype=float)
    idx = np.argmax(np.abs(matrix), axis=1)
    sign = matrix[np.arange(3), idx]
    return v[..., idx] * sign


def body_to_flu(v, frame: str) -> np.ndarray:
    """Body vectors ``(..., 3)`` given in ``frame`` (FLU or FRD) as FLU."""
    frame = check_frame(frame, 'body')
    return np.array(v, dtype=float) if frame == 'FLU' else _signed_permutation(v, FRD_TO_FLU)


def flu_to_body(v, frame: str) -> np.ndarray:
    """FLU body vectors as ``frame`` (the inverse of :func:`body_to_flu`)."""
    return body_to_flu(v, frame)             # both conversions are their own inverse


def nav_to_enu(v, frame: str) -> np.ndarray:
    """Navigation-frame vectors ``(..., 3)`` given in ``frame`` (ENU or NED) as ENU."""
    frame = check_frame(frame, 'nav')
    return np.array(v, dtype=float) if frame == 'ENU' else _signed_permutation(v, NED_TO_ENU)


def enu_to_nav(v, frame: str) -> np.ndarray:
    """ENU vectors as ``frame`` (the inverse of :func:`nav_to_enu`)."""
    return nav_to_enu(v, frame)


def quat_nb_from_euler(roll, pitch, yaw, nav_frame: str = 'ENU', body_frame: str = 'FLU',
                       degrees: bool = False) -> np.ndarray:
    """``quat_nb`` (ENU/FLU, scipy xyzw, ``(n, 4)``) from Z-Y-X Euler angles of ``C_nb`` in the
    given frame pair (see the module docstring for the angles' meaning in each)."""
    nav_frame, body_frame = check_frame(nav_frame, 'nav'), check_frame(body_frame, 'body')
    ypr = np.stack(np.broadcast_arrays(np.asarray(yaw, float), np.asarray(pitch, float),
                                       np.asarray(roll, float)), axis=-1).reshape(-1, 3)
    C = Rotation.from_euler('ZYX', ypr, degrees=degrees).as_matrix()
    if nav_frame == 'NED':
        C = NED_TO_ENU @ C
    if body_frame == 'FRD':
        C = C @ FRD_TO_FLU
    return Rotation.from_matrix(C).as_quat()


def euler_from_quat_nb(quat_nb, nav_frame: str = 'ENU', body_frame: str = 'FLU',
                       degrees: bool = False) -> np.ndarray:
    """``(n, 3)`` roll, pitch, yaw of ``quat_nb`` (ENU/FLU) expressed in the given frame pair (the
    inverse of :func:`quat_nb_from_euler`)."""
    nav_frame, body_frame = check_frame(nav_frame, 'nav'), check_frame(body_frame, 'body')
    C = Rotation.from_quat(np.reshape(quat_nb, (-1, 4))).as_matrix()
    if nav_frame == 'NED':
        C = NED_TO_ENU @ C
    if body_frame == 'FRD':
        C = C @ FRD_TO_FLU
    return Rotation.from_matrix(C).as_euler('ZYX', degrees=degrees)[:, ::-1]
