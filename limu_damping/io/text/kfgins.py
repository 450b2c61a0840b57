"""The KF-GINS text layout (i2Nav-WHU/KF-GINS, its README "Data format" and ``src/fileio``; the
awesome-gins-datasets use the same): read for ``limu-damping import kf-gins``, written by
``export kf-gins``.

IMU file
    one sample per line, numbers separated by spaces, tabs or commas: GNSS seconds of week (s),
    Δθ x y z (rad), Δv x y z (m/s), increments over the interval ending at the stamp, body
    forward-right-down (FRD). Columns past the seventh (an odometer) are ignored, as KF-GINS does
    with ``imudatalen: 7``. The binary form (``.bin``: seven little-endian float64 per record) is
    read too.
GNSS file
    time (s), latitude, longitude (deg), ellipsoidal height (m), position σ north, east, down (m):
    7 columns. KF-GINS also reads 13-column files and takes the σ from columns 8-10; so does this
    reader (the other columns are not documented and are ignored). No velocity: the bag gets
    /gps/fix only.
Reference (``.nav``, the ground truth and KF-GINS's own output)
    GNSS week, seconds of week, latitude, longitude (deg), height (m), velocity north, east, down
    (m/s), roll, pitch, yaw (deg: Z-Y-X Euler angles of FRD to NED).

Times are GNSS seconds of week; a week rollover inside a file (a drop of more than half a week) is
unwrapped. The body and navigation frames are fixed (FRD, NED) and converted to FLU/ENU by
:mod:`limu_damping.core.common.frames`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from limu_damping.core.common import frames
from limu_damping.io.text.csv_format import check_increasing
from limu_damping.io.text.series import GnssSeries, ImuSeries, ReferenceSeries
from limu_damping.io.text.table import TableError, read_table, time_to_ns

__all__ = ['read_imu', 'read_gnss', 'read_nav', 'write_imu', 'write_gnss', 'write_nav',
           'WEEK_NS']

WEEK_NS = 604_800 * 1_000_000_000
IMU_COLUMNS = ('time_s', 'dtheta_x_rad', 'dtheta_y_rad', 'dtheta_z_rad', 'dv_x_m_s', 'dv_y_m_s',
               'dv_z_m_s')
GNSS_COLUMNS = ('time_s', 'lat_deg', 'lon_deg', 'h_m', 'sigma_n_m', 'sigma_e_m', 'sigma_d_m')
NAV_COLUMNS = ('week', 'time_s', 'lat_deg', 'lon_deg', 'h_m', 'vel_n_m_s', 'vel_e_m_s',
               'vel_d_m_s', 'roll_deg', 'pitch_deg', 'yaw_deg')
DEG = np.pi / 180.0


def _unwrap_weeks(t_ns: np.ndarray) -> np.ndarray:
    drop = np.diff(t_ns) < -WEEK_NS // 2
    if not drop.any():
        return t_ns
    return t_ns + WEEK_NS * np.concatenate([[0], np.cumsum(drop)])


def _times(table, texts, column: str) -> np.ndarray:
    try:
        t_ns = time_to_ns(texts[column], 's')
    except ValueError as exc:
        raise table.error(int(str(exc)), column, 'cannot read the time') from None
    t_ns = _unwrap_weeks(t_ns)
    check_increasing(table, t_ns, column)
    return t_ns


def read_imu(path: str | Path, time_offset_ns: int = 0) -> ImuSeries:
    """A KF-GINS IMU file (text, or binary with the ``.bin`` suffix) as an :class:`ImuSeries` (FLU
    increments)."""
    path = Path(path)
    if path.suffix.lower() == '.bin':
        return _read_imu_bin(path, time_offset_ns)
    table, texts = read_table(path, header=False, names=IMU_COLUMNS, min_columns=7,
                              any_separator=True, text_columns=('time_s',))
    t_ns = _times(table, texts, 'time_s')
    d = table.data
    return ImuSeries(t_ns + int(time_offset_ns), frames.body_to_flu(d[:, 1:4], 'FRD'),
                     frames.body_to_flu(d[:, 4:7], 'FRD'), 'increment', 'increment')


def _read_imu_bin(path: Path, time_offset_ns: int) -> ImuSeries:
    if not path.is_file():
        raise TableError(f'{path}: no such file')
    raw = np.fromfile(path, dtype='<f8')
    if raw.size == 0 or raw.size % 7:
        raise TableError(f'{path}: {raw.size * 8} bytes is not a whole number of 56-byte records '
                         '(7 float64: time, dtheta xyz, dv xyz)')
    d = raw.reshape(-1, 7)
    bad = ~np.isfinite(d)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise TableError(f'{path}: record {row + 1}: field {IMU_COLUMNS[col]}: not a finite '
                         f'number ({float(d[row, col])!r})')
    t_ns = _unwrap_weeks(np.round(d[:, 0] * 1e9).astype(np.int64))
    bad = np.flatnonzero(np.diff(t_ns) <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise TableError(f'{path}: record {k + 1}: field time_s: {float(d[k, 0])!r} is not after '
                         f"the previous record's {float(d[k - 1, 0])!r} (times must increase)")
    return ImuSeries(t_ns + int(time_offset_ns), frames.body_to_flu(d[:, 1:4], 'FRD'),
                     frames.body_to_flu(d[:, 4:7], 'FRD'), 'increment', 'increment')


def read_gnss(path: str | Path, time_offset_ns: int = 0) -> GnssSeries:
    """A KF-GINS GNSS file (7 or 13 columns) as a :class:`GnssSeries` (σ in ENU, no velocity)."""
    table, texts = read_table(path, header=False, names=GNSS_COLUMNS, min_columns=7,
                              any_separator=True, text_columns=('time_s',))
    ncol = table.data.shape[1]
    if ncol not in (7, 13):
        raise TableError(f'{table.path}:{table.first_data_line}: {ncol} columns, expected 7 (time, '
                         'lat, lon, h, sigma N E D) or 13 (sigma in columns 8-10)')
    t_ns = _times(table, texts, 'time_s')
    d = table.data
    sigma_ned = d[:, 4:7] if ncol == 7 else d[:, 7:10]
    for k, name, limit in ((1, 'lat_deg', 90.0), (2, 'lon_deg', 360.0)):
        bad = np.flatnonzero(np.abs(d[:, k]) > limit)
        if bad.size:
            raise table.error(int(bad[0]), name, f'{float(d[bad[0], k])!r} is out of range')
    return GnssSeries(t_ns + int(time_offset_ns), d[:, 1:4].copy(),
                      np.abs(frames.nav_to_enu(sigma_ned, 'NED')))


def read_nav(path: str | Path, time_offset_ns: int = 0) -> ReferenceSeries:
    """A KF-GINS ``.nav`` trajectory (ground truth or KF-GINS's output) as a reference."""
    table, texts = read_table(path, header=False, names=NAV_COLUMNS, min_columns=11,
                              any_separator=True, text_columns=('time_s',))
    d = table.data
    t_ns = _times(table, texts, 'time_s')
    lla = np.stack([d[:, 2] * DEG, d[:, 3] * DEG, d[:, 4]], axis=1)
    vel = frames.nav_to_enu(d[:, 5:8], 'NED')
    quat = frames.quat_nb_from_euler(d[:, 8], d[:, 9], d[:, 10], 'NED', 'FRD', degrees=True)
    return ReferenceSeries(t_ns + int(time_offset_ns), lla, vel, quat, source=f'file {path}')


# ------------------------------------------------------------------------------------- writers

def _seconds(t_ns) -> list[str]:
    """Exact decimal seconds of int64 ns (what :func:`time_to_ns` reads back bit for bit)."""
    t = np.asarray(t_ns, np.int64)
    sec, ns = np.divmod(t, 1_000_000_000)
    return [f'{s}.{n:09d}' for s, n in zip(sec.tolist(), ns.tolist())]


def _write_rows(path, first: list[str], cols: list[np.ndarray]) -> None:
    data = np.column_stack(cols)
    with open(path, 'w', encoding='utf-8') as f:
        for t, row in zip(first, data.tolist()):
            f.write(t + ' ' + ' '.join(repr(x) for x in row) + '\n')


def write_imu(path, t_ns, dtheta_b, dv_b) -> None:
    """A KF-GINS IMU text file from FLU increments (written in FRD), time in seconds."""
    th, dv = frames.flu_to_body(dtheta_b, 'FRD'), frames.flu_to_body(dv_b, 'FRD')
    _write_rows(path, _seconds(t_ns), [th, dv])


def write_gnss(path, gnss: GnssSeries) -> None:
    """A 7-column KF-GINS GNSS file (σ north, east, down)."""
    sig = np.abs(frames.enu_to_nav(gnss.sigma_enu, 'NED'))
    _write_rows(path, _seconds(gnss.t_ns), [gnss.lat_lon_h_deg, sig])


def write_nav(path, ref: ReferenceSeries, week: int = 0) -> None:
    """A KF-GINS ``.nav`` file from a reference (velocity and attitude required)."""
    rpy = frames.euler_from_quat_nb(ref.quat_nb, 'NED', 'FRD', degrees=True)
    rpy[:, 2] = np.mod(rpy[:, 2], 360.0)
    first = [f'{week} {s}' for s in _seconds(ref.t_ns)]
    _write_rows(path, first, [np.degrees(ref.lla[:, :2]), ref.lla[:, 2:3],
                              frames.enu_to_nav(ref.vel_enu, 'NED'), rpy])
