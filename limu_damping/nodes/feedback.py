"""Tight coupling between the two live nodes: the wire form of the request and echo messages (the
protocol and both of its ends: :mod:`limu_damping.core.common.coupling`).

Both messages are ``diagnostic_msgs/msg/DiagnosticStatus`` with key/value pairs, self-describing and
exact (floats as ``repr``, stamps as integer nanoseconds):

* request, /limu/feedback/request (secondary -> primary): ``session``, ``seq``, ``t_apply_ns``,
  ``gyro_drift_b_rad_s.{x,y,z}``, ``accel_bias_b_mps2.{x,y,z}`` -- cumulative totals, not increments;
  with ``feedback_fusion: filter`` also ``gyro_drift_sigma_b_rad_s.{x,y,z}`` (the secondary's
  gyro-bias sigma: the primary's drift filters take the request as an observation);
* echo, /limu/feedback/applied (primary -> secondary): ``session``, ``seq``, ``t_from_ns`` and the
  applied totals under the same keys (accelerometer totals zero: the primary corrects gyros only),
  plus the previous applied step under ``prev.*`` (so one lost echo loses nothing even when the next
  request is applied before the periodic re-echo).

``session`` identifies one run of the secondary node, so that a restarted secondary (``seq`` from 1
again) is obeyed, and an echo of an older session does not acknowledge a new request. QoS: reliable,
TRANSIENT_LOCAL, depth 1 (:func:`feedback_qos`): a restarted node receives the latest message.
"""
from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from limu_damping.core.common.coupling import FeedbackEcho, FeedbackRequest

__all__ = ['REQUEST_NAME', 'ECHO_NAME', 'encode_request', 'decode_request', 'encode_echo',
           'decode_echo', 'feedback_qos']

REQUEST_NAME = 'limu_damping/feedback_request'
ECHO_NAME = 'limu_damping/feedback_applied'
_G = 'gyro_drift_b_rad_s'
_A = 'accel_bias_b_mps2'
_S = 'gyro_drift_sigma_b_rad_s'


def _status(name: str, items: list[tuple[str, str]]) -> DiagnosticStatus:
    return DiagnosticStatus(level=DiagnosticStatus.OK, name=name, message='', hardware_id='limu',
                            values=[KeyValue(key=k, value=v) for k, v in items])


def _vec_items(prefix: str, v) -> list[tuple[str, str]]:
    v = np.asarray(v, float).reshape(3)
    return [(f'{prefix}.{a}', repr(float(x))) for a, x in zip('xyz', v)]


def _values(msg, name: str) -> dict[str, str]:
    if msg.name != name:
        raise ValueError(f'feedback message named {msg.name!r}, expected {name!r}')
    return {kv.key: kv.value for kv in msg.values}


def _int(d: dict, key: str) -> int:
    try:
        return int(d[key])
    except (KeyError, ValueError):
        raise ValueError(f'feedback message: missing or invalid {key!r}') from None


def _vec(d: dict, prefix: str) -> np.ndarray:
    try:
        v = np.array([float(d[f'{prefix}.{a}']) for a in 'xyz'])
    except (KeyError, ValueError):
        raise ValueError(f'feedback message: missing or invalid {prefix}') from None
    if not np.all(np.isfinite(v)):
        raise ValueError(f'feedback message: non-finite {prefix}')
    return v


def encode_request(req: FeedbackRequest, session: str) -> DiagnosticStatus:
    """The request as a DiagnosticStatus (exact: ``repr`` floats, integer ns)."""
    return _status(REQUEST_NAME, [('session', str(session)), ('seq', str(int(req.seq))),
                                  ('t_apply_ns', str(int(req.t_apply_ns)))]
                   + _vec_items(_G, req.gyro_drift_b) + _vec_items(_A, req.accel_bias_b)
                   + ([] if req.gyro_sigma_b is None else _vec_items(_S, req.gyro_sigma_b)))


def decode_request(msg) -> tuple[str, FeedbackRequest]:
    """``(session, FeedbackRequest)``; raises ValueError on a malformed message."""
    d = _values(msg, REQUEST_NAME)
    sigma = _vec(d, _S) if f'{_S}.x' in d else None
    return d.get('session', ''), FeedbackRequest(_int(d, 'seq'), _int(d, 't_apply_ns'), _vec(d, _G),
                                                 _vec(d, _A), sigma)


def _echo_items(echo: FeedbackEcho, p: str = '') -> list[tuple[str, str]]:
    return ([(p + 'session', str(echo.session)), (p + 'seq', str(int(echo.seq))),
             (p + 't_from_ns', str(int(echo.t_from_ns)))]
            + _vec_items(p + _G, echo.gyro_drift_b) + _vec_items(p + _A, echo.accel_bias_b))


def encode_echo(echo: FeedbackEcho) -> DiagnosticStatus:
    """The echo as a DiagnosticStatus (with the previous step under ``prev.*`` keys)."""
    items = _echo_items(echo)
    if echo.previous is not None:
        items += _echo_items(echo.previous, 'prev.')
    return _status(ECHO_NAME, items)


def decode_echo(msg) -> FeedbackEcho:
    """The echo; raises ValueError on a malformed message."""
    d = _values(msg, ECHO_NAME)

    def one(p):
        return FeedbackEcho(d.get(p + 'session', ''), _int(d, p + 'seq'), _int(d, p + 't_from_ns'),
                            _vec(d, p + _G), _vec(d, p + _A))
    echo = one('')
    if 'prev.seq' in d:
        echo.previous = one('prev.')
    return echo


def feedback_qos():
    """Reliable, TRANSIENT_LOCAL, depth 1: the latest request/echo reaches a (re)started node."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
