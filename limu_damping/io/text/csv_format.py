"""The generic CSV layout of ``limu-damping import csv`` / ``export csv`` (docs/importing.md).

Three files, each a header row of column names (units in the names) after optional ``# key: value``
metadata lines; columns in any order, unknown columns ignored (and listed). The frames are stated,
by a metadata line or a command-line option (the option wins); there is no default frame.

IMU (``body_frame: FLU|FRD``)
    one time column ``time_s`` | ``time_ms`` | ``time_us`` | ``time_ns``; gyro as rates
    ``gyro_{x,y,z}_rad_s`` | ``gyro_{x,y,z}_deg_s`` or increments ``dtheta_{x,y,z}_rad`` |
    ``dtheta_{x,y,z}_deg``; accelerometer as rates ``accel_{x,y,z}_m_s2`` | ``accel_{x,y,z}_g``
    or increments ``dv_{x,y,z}_m_s``. A rate is the average over the interval that ends at the
    stamp, an increment the integral over it.
GNSS (``nav_frame: ENU|NED``)
    time; ``lat_deg``, ``lon_deg``, ``h_m`` (WGS-84 ellipsoidal height); ``sigma_{x,y,z}_m`` (1σ
    position, navigation-frame axes); optionally ``vel_{x,y,z}_m_s`` with ``sigma_vel_{x,y,z}_m_s``.
Reference (``nav_frame``, and ``body_frame`` with attitude)
    time; ``lat_deg``, ``lon_deg``, ``h_m``; optionally ``vel_{x,y,z}_m_s``; optionally
    ``roll_deg``, ``pitch_deg``, ``yaw_deg`` (Z-Y-X Euler angles of body to navigation in the stated
    frames; :mod:`limu_damping.core.common.frames`).

Every value must be finite and the times strictly increasing; a breach is one :class:`TableError`
naming the file, line and column.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from limu_damping.core.common import frames
from limu_damping.io.text.series import GnssSeries, ImuSeries, ReferenceSeries
from limu_damping.io.text.table import TIME_UNITS_NS, Table, TableError, read_table, time_to_ns

__all__ = ['read_imu_csv', 'read_gnss_csv', 'read_reference_csv', 'write_imu_csv',
           'write_gnss_csv', 'write_reference_csv', 'STANDARD_GRAVITY']

STANDARD_GRAVITY = 9.80665
DEG = np.pi / 180.0
AXES = ('x', 'y', 'z')
TIME_COLUMNS = tuple(f'time_{u}' for u in TIME_UNITS_NS)
#: family pattern -> (kind, factor to SI)
GYRO_FAMILIES = {'gyro_{}_rad_s': ('rate', 1.0), 'gyro_{}_deg_s': ('rate', DEG),
                 'dtheta_{}_rad': ('increment', 1.0), 'dtheta_{}_deg': ('increment', DEG)}
ACCEL_FAMILIES = {'accel_{}_m_s2': ('rate', 1.0), 'accel_{}_g': ('rate', STANDARD_GRAVITY),
                  'dv_{}_m_s': ('increment', 1.0)}
POSITION = ('lat_deg', 'lon_deg', 'h_m')
ATTITUDE = ('roll_deg', 'pitch_deg', 'yaw_deg')


def _family(table: Table, families: dict, what: str, required: bool = True):
    """``(pattern, (kind, factor))`` of the one complete x/y/z column family present, or None."""
    found = []
    for pattern, spec in families.items():
        cols = [pattern.format(a) for a in AXES]
        present = [c for c in cols if c in table.names]
        if len(present) == 3:
            found.append((pattern, spec))
        elif present:
            missing = ', '.join(c for c in cols if c not in present)
            raise TableError(f'{table.path}:{table.header_line}: missing column {missing} '
                             f'(the {what} needs all three axes)')
    if len(found) > 1:
        raise TableError(f'{table.path}:{table.header_line}: the {what} is given twice ('
                         + ' and '.join(p.format('x') + '...' for p, _ in found) + ')')
    if not found and required:
        names = ' | '.join(p.format('{x,y,z}') for p in families)
        raise TableError(f'{table.path}:{table.header_line}: missing columns for the {what}: '
                         f'{names}')
    return found[0] if found else None


def _vectors(table: Table, pattern: str, factor: float = 1.0) -> np.ndarray:
    return np.stack([table.column(pattern.format(a)) for a in AXES], axis=1) * factor


def _require(table: Table, names, what: str) -> None:
    missing = [n for n in names if n not in table.names]
    if missing:
        raise TableError(f'{table.path}:{table.header_line}: missing column '
                         f'{", ".join(missing)} ({what})')


def _frame(table: Table, option: str | None, key: str, kind: str) -> str:
    """The frame from the option or the ``# key:`` line, checked; a missing or unknown one is a
    one-line error."""
    value, where = (option, f'--{key.replace("_", "-")}') if option else (table.meta.get(key),
                                                                           f'# {key}:')
    if value is None:
        known = '|'.join(frames.BODY_FRAMES if kind == 'body' else frames.NAV_FRAMES)
        raise TableError(f'{table.path}: the {kind} frame is not stated: add a line '
                         f'"# {key}: {known}" or give --{key.replace("_", "-")}')
    try:
        return frames.check_frame(value, kind)
    except ValueError as exc:
        raise TableError(f'{table.path}: {where} {exc}') from None


def _read(path, required_hint: str):
    def time_column(names):
        times = [c for c in TIME_COLUMNS if c in names]
        if len(times) != 1:
            raise TableError(f'{path}: ' + ('missing the time column' if not times else
                                           'two time columns')
                             + f' (one of {", ".join(TIME_COLUMNS)}; {required_hint})')
        return times
    table, texts = read_table(path, header=True, text_columns=time_column)
    time_col = next(iter(texts))
    try:
        t_ns = time_to_ns(texts[time_col], time_col.split('_', 1)[1])
    except ValueError as exc:
        raise table.error(int(str(exc)), time_col, 'cannot read the time') from None
    return table, time_col, t_ns


def check_increasing(table: Table, t_ns: np.ndarray, column: str) -> None:
    """One-line :class:`TableError` at the first stamp that is not after the one before."""
    if t_ns.size > 1:
        bad = np.flatnonzero(np.diff(t_ns) <= 0)
        if bad.size:
            k = int(bad[0]) + 1
            raise table.error(k, column, f'time {t_ns[k] * 1e-9:.9f} s is not after the previous '
                              f"sample's {t_ns[k - 1] * 1e-9:.9f} s (times must increase)")


def _used(table: Table, used) -> list[str]:
    return [n for n in table.names if n not in set(used)]


def read_imu_csv(path: str | Path, body_frame: str | None = None,
                 time_offset_ns: int = 0) -> tuple[ImuSeries, dict]:
    """An IMU CSV (module docstring) as an :class:`ImuSeries` in FLU, and what was read:
    ``{'body_frame', 'gyro', 'accel', 'time_column', 'ignored_columns'}``."""
    table, time_col, t_ns = _read(path, 'the IMU file')
    frame = _frame(table, body_frame, 'body_frame', 'body')
    g_pat, (g_kind, g_fac) = _family(table, GYRO_FAMILIES, 'gyro')
    a_pat, (a_kind, a_fac) = _family(table, ACCEL_FAMILIES, 'accelerometer')
    check_increasing(table, t_ns, time_col)
    series = ImuSeries(t_ns + int(time_offset_ns),
                       frames.body_to_flu(_vectors(table, g_pat, g_fac), frame),
                       frames.body_to_flu(_vectors(table, a_pat, a_fac), frame), g_kind, a_kind)
    used = [time_col] + [p.format(a) for p in (g_pat, a_pat) for a in AXES]
    return series, {'body_frame': frame, 'gyro': g_pat.format('xyz'), 'accel': a_pat.format('xyz'),
                    'time_column': time_col, 'ignored_columns': _used(table, used)}


def read_gnss_csv(path: str | Path, nav_frame: str | None = None,
                  time_offset_ns: int = 0) -> tuple[GnssSeries, dict]:
    """A GNSS CSV (module docstring) as a :class:`GnssSeries` in ENU, and what was read."""
    table, time_col, t_ns = _read(path, 'the GNSS file')
    frame = _frame(table, nav_frame, 'nav_frame', 'nav')
    _require(table, POSITION, 'the position')
    _require(table, [f'sigma_{a}_m' for a in AXES], 'the position sigma')
    used = [time_col, *POSITION] + [f'sigma_{a}_m' for a in AXES]
    vel = sig_vel = None
    if any(f'vel_{a}_m_s' in table.names for a in AXES):
        _require(table, [f'vel_{a}_m_s' for a in AXES], 'the velocity')
        _require(table, [f'sigma_vel_{a}_m_s' for a in AXES], 'the velocity sigma')
        vel = frames.nav_to_enu(_vectors(table, 'vel_{}_m_s'), frame)
        sig_vel = np.abs(frames.nav_to_enu(_vectors(table, 'sigma_vel_{}_m_s'), frame))
        used += [f'{p}_{a}_m_s' for p in ('vel', 'sigma_vel') for a in AXES]
    check_increasing(table, t_ns, time_col)
    _check_position(table)
    sigma = np.abs(frames.nav_to_enu(_vectors(table, 'sigma_{}_m'), frame))
    lat_lon_h = np.stack([table.column(c) for c in POSITION], axis=1)
    return (GnssSeries(t_ns + int(time_offset_ns), lat_lon_h, sigma, vel, sig_vel),
            {'nav_frame': frame, 'velocity': vel is not None, 'time_column': time_col,
             'ignored_columns': _used(table, used)})


def _check_position(table: Table) -> None:
    for name, limit in (('lat_deg', 90.0), ('lon_deg', 360.0)):
        v = table.column(name)
        bad = np.flatnonzero(np.abs(v) > limit)
        if bad.size:
            raise table.error(int(bad[0]), name, f'{float(v[bad[0]])!r} is out of range '
                              f'(|value| <= {limit:g} degrees)')


def read_reference_csv(path: str | Path, nav_frame: str | None = None,
                       body_frame: str | None = None, time_offset_ns: int = 0) -> ReferenceSeries:
    """A reference CSV (module docstring) as a :class:`ReferenceSeries` (ENU/FLU)."""
    table, time_col, t_ns = _read(path, 'the reference file')
    _require(table, POSITION, 'the reference position')
    check_increasing(table, t_ns, time_col)
    _check_position(table)
    lla = np.stack([table.column('lat_deg') * DEG, table.column('lon_deg') * DEG,
                    table.column('h_m')], axis=1)
    vel = quat = None
    has_vel = any(f'vel_{a}_m_s' in table.names for a in AXES)
    has_att = any(c in table.names for c in ATTITUDE)
    if has_vel or has_att:
        nav = _frame(table, nav_frame, 'nav_frame', 'nav')
    if has_vel:
        _require(table, [f'vel_{a}_m_s' for a in AXES], 'the reference velocity')
        vel = frames.nav_to_enu(_vectors(table, 'vel_{}_m_s'), nav)
    if has_att:
        _require(table, ATTITUDE, 'the reference attitude')
        body = _frame(table, body_frame, 'body_frame', 'body')
        quat = frames.quat_nb_from_euler(table.column('roll_deg'), table.column('pitch_deg'),
                                         table.column('yaw_deg'), nav, body, degrees=True)
    return ReferenceSeries(t_ns + int(time_offset_ns), lla, vel, quat, source=f'file {path}')


# ------------------------------------------------------------------------------------- writers

def _write(path: str | Path, meta: dict, names: list[str], t_ns: np.ndarray,
           columns: list[np.ndarray]) -> None:
    """Header, metadata and rows; floats as ``%.17g`` (they read back bit for bit), time in ns."""
    data = np.column_stack([np.asarray(c, float) for c in columns]) if columns else None
    with open(path, 'w', encoding='utf-8') as f:
        for k, v in meta.items():
            f.write(f'# {k}: {v}\n')
        f.write(','.join(['time_ns'] + names) + '\n')
        body = np.column_stack([np.asarray(t_ns, np.int64).astype(object), data.astype(object)])
        fmt = ['%d'] + ['%.17g'] * data.shape[1]
        np.savetxt(f, body, fmt=fmt, delimiter=',')


def write_imu_csv(path, t_ns, gyro_b, accel_b, *, kind: str = 'rate', body_frame: str = 'FLU',
                  comment: str = '') -> None:
    """An IMU CSV from FLU ``gyro_b`` / ``accel_b`` (rates, or increments with ``kind``
    'increment'), written in ``body_frame``."""
    body_frame = frames.check_frame(body_frame, 'body')
    if kind == 'rate':
        names = [f'gyro_{a}_rad_s' for a in AXES] + [f'accel_{a}_m_s2' for a in AXES]
    else:
        names = [f'dtheta_{a}_rad' for a in AXES] + [f'dv_{a}_m_s' for a in AXES]
    g, a = frames.flu_to_body(gyro_b, body_frame), frames.flu_to_body(accel_b, body_frame)
    meta = {'body_frame': body_frame, **({'comment': comment} if comment else {})}
    _write(path, meta, names, t_ns, [g[:, 0], g[:, 1], g[:, 2], a[:, 0], a[:, 1], a[:, 2]])


def write_gnss_csv(path, gnss: GnssSeries, *, nav_frame: str = 'ENU', comment: str = '') -> None:
    """A GNSS CSV from a :class:`GnssSeries` (ENU), written in ``nav_frame``."""
    nav_frame = frames.check_frame(nav_frame, 'nav')
    sig = np.abs(frames.enu_to_nav(gnss.sigma_enu, nav_frame))
    names = list(POSITION) + [f'sigma_{a}_m' for a in AXES]
    cols = [gnss.lat_lon_h_deg[:, 0], gnss.lat_lon_h_deg[:, 1], gnss.lat_lon_h_deg[:, 2],
            sig[:, 0], sig[:, 1], sig[:, 2]]
    if gnss.vel_enu is not None:
        v = frames.enu_to_nav(gnss.vel_enu, nav_frame)
        sv = np.abs(frames.enu_to_nav(gnss.sigma_vel_enu, nav_frame))
        names += [f'vel_{a}_m_s' for a in AXES] + [f'sigma_vel_{a}_m_s' for a in AXES]
        cols += [v[:, 0], v[:, 1], v[:, 2], sv[:, 0], sv[:, 1], sv[:, 2]]
    meta = {'nav_frame': nav_frame, **({'comment': comment} if comment else {})}
    _write(path, meta, names, gnss.t_ns, cols)


def write_reference_csv(path, ref: ReferenceSeries, *, nav_frame: str = 'ENU',
                        body_frame: str = 'FLU', comment: str = '') -> None:
    """A reference CSV from a :class:`ReferenceSeries`, written in the given frames."""
    nav_frame = frames.check_frame(nav_frame, 'nav')
    body_frame = frames.check_frame(body_frame, 'body')
    names = list(POSITION)
    cols = [np.degrees(ref.lla[:, 0]), np.degrees(ref.lla[:, 1]), ref.lla[:, 2]]
    if ref.vel_enu is not None:
        v = frames.enu_to_nav(ref.vel_enu, nav_frame)
        names += [f'vel_{a}_m_s' for a in AXES]
        cols += [v[:, 0], v[:, 1], v[:, 2]]
    if ref.quat_nb is not None:
        rpy = frames.euler_from_quat_nb(ref.quat_nb, nav_frame, body_frame, degrees=True)
        names += list(ATTITUDE)
        cols += [rpy[:, 0], rpy[:, 1], rpy[:, 2]]
    meta = {'nav_frame': nav_frame, 'body_frame': body_frame,
            **({'comment': comment} if comment else {})}
    _write(path, meta, names, ref.t_ns, cols)
