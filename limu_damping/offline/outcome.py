"""Why a processing level that should have run produced no output (``process`` and ``run`` exit 4).

Both tools know what each level was given; when a level's output is empty the reason is read from
its own state (the secondary's alignment status and counters, the input checks' counts), so the
line says what to change, e.g. ``secondary never aligned: the stationary alignment needs 60 s of IMU
data at rest, the run had 20.0 s``.
"""
from __future__ import annotations

__all__ = ['primary_silence', 'secondary_silence']


def _late_gps(checks: dict | None) -> str:
    n = (checks or {}).get('gps_late', 0)
    return f'; {n} GPS messages dropped as late by the input checks (gps_max_late_s)' if n else ''


def primary_silence(n_in: int, counts_line: str = '') -> str:
    """The primary level had ``n_in`` IMU messages and accepted none."""
    if n_in == 0:
        return 'primary got no IMU messages'
    return f'primary accepted none of {n_in} IMU messages' + (f' ({counts_line})' if counts_line else '')


def secondary_silence(diagnostics: dict, imu_span_s: float | None, values: dict,
                      checks: dict | None = None) -> str:
    """The secondary level published no navigation: why, in one line.

    Parameters
    ----------
    diagnostics : dict
        :meth:`SecondaryProcessor.diagnostics` at the end of the run.
    imu_span_s : float or None
        Seconds of IMU data the secondary processed (None: none).
    values : dict
        Its parameter values (``alignment``, ``alignment_duration_s``, ``motion_alignment_max_s``).
    checks : dict, optional
        Its input checks' counts (late GPS dropped before the processor).
    """
    al = diagnostics.get('alignment', {})
    counts = diagnostics.get('counts', {})
    if not counts.get('imu') or imu_span_s is None:
        return 'secondary got no IMU samples (the primary published none)'
    kind = al.get('kind', values.get('alignment', 'auto'))
    state = al.get('state', '')
    span = f'the run had {imu_span_s:.1f} s'
    if state == 'aligning':
        why = str(al.get('reason', ''))
        again = f' after {why}' if why else ''
        dur = float(values.get('alignment_duration_s', 60.0))
        if kind == 'stationary' or (kind == 'auto' and not al.get('moving')):
            text = (f'secondary never aligned{again}: the stationary alignment needs {dur:g} s of IMU '
                    f'data at rest, {span}')
            if kind == 'auto':
                text += ' (auto: or GPS velocity in motion for the in-motion alignment)'
            return text + _late_gps(checks)
        n_vel = al.get('gps_vel_in_window', 0)
        return (f'secondary never aligned{again}: the in-motion alignment needs GPS velocity over a '
                f'turn or a speed change (up to {float(values.get("motion_alignment_max_s", 0)):g} s), '
                f'{span}, {n_vel} GPS velocities in its window' + _late_gps(checks))
    if state == 'aligned':
        return (f"secondary aligned ({al.get('method', kind)}) only at the end of the data, {span}: "
                'no navigation output after it')
    return f'secondary produced no navigation (alignment {state or "unknown"}), {span}'
