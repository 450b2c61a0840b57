"""Tight coupling between the two live nodes: the request/echo messages and the primary's side of the
exchange (protocol: :mod:`limu_damping.core.common.coupling`).

Both messages are ``diagnostic_msgs/msg/DiagnosticStatus`` with key/value pairs, self-describing and
exact (floats as ``repr``, stamps as integer nanoseconds):

* request, /limu/feedback/request (secondary -> primary): ``session``, ``seq``, ``t_apply_ns``,
  ``gyro_drift_b_rad_s.{x,y,z}``, ``accel_bias_b_mps2.{x,y,z}`` -- cumulative totals, not increments;
* echo, /limu/feedback/applied (primary -> secondary): ``session``, ``seq``, ``t_from_ns`` and the
  applied totals under the same keys (accelerometer totals zero: the primary corrects gyros only),
  plus the previous applied step under ``prev.*`` (so one lost echo loses nothing even when the next
  request is applied before the periodic re-echo).

``session`` identifies one run of the secondary node, so that a restarted secondary (``seq`` from 1
again) is obeyed, and an echo of an older session does not acknowledge a new request. QoS: reliable,
TRANSIENT_LOCAL, depth 1 (:func:`feedback_qos`): a restarted node receives the latest message.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from limu_damping.core.common.coupling import FeedbackRequest

__all__ = ['REQUEST_NAME', 'ECHO_NAME', 'FeedbackEcho', 'encode_request', 'decode_request',
           'encode_echo', 'decode_echo', 'feedback_qos', 'PrimaryFeedback']

REQUEST_NAME = 'limu_damping/feedback_request'
ECHO_NAME = 'limu_damping/feedback_applied'
_G = 'gyro_drift_b_rad_s'
_A = 'accel_bias_b_mps2'


@dataclass
class FeedbackEcho:
    """What the primary applied: totals from its sample stamped ``t_from_ns`` on."""

    session: str
    seq: int
    t_from_ns: int
    gyro_drift_b: np.ndarray
    accel_bias_b: np.ndarray
    previous: 'FeedbackEcho | None' = None     # the step before (covers one lost echo)

    def steps(self) -> list['FeedbackEcho']:
        """Oldest first: feed each to :meth:`SecondaryProcessor.add_primary_echo` in this order."""
        return ([self.previous] if self.previous is not None else []) + [self]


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
                   + _vec_items(_G, req.gyro_drift_b) + _vec_items(_A, req.accel_bias_b))


def decode_request(msg) -> tuple[str, FeedbackRequest]:
    """``(session, FeedbackRequest)``; raises ValueError on a malformed message."""
    d = _values(msg, REQUEST_NAME)
    return d.get('session', ''), FeedbackRequest(_int(d, 'seq'), _int(d, 't_apply_ns'), _vec(d, _G),
                                                 _vec(d, _A))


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


class PrimaryFeedback:
    """The primary's side: keep the newest request, apply it from the first sample with stamp
    ``>= t_apply_ns`` (``delta = total - applied``), and describe what is applied for the echo.

    Usage per sample (before :meth:`PrimaryProcessor.process` of that sample)::

        delta = fb.before_sample(t_ns)
        if delta is not None:
            proc.apply_external_drift(delta)     # and publish fb.echo() at once
    """

    def __init__(self):
        self.newest: tuple[str, FeedbackRequest] | None = None
        self.applied_id: tuple[str, int] | None = None
        self.session = ''
        self.seq = 0
        self.t_from_ns = 0
        self.applied_g = np.zeros(3)
        self.previous: FeedbackEcho | None = None
        self.n_requests = self.n_applied = self.n_ignored = 0

    def on_request(self, session: str, req: FeedbackRequest) -> bool:
        """Keep ``req`` if it is newer than the newest kept (or from another session)."""
        self.n_requests += 1
        if self.newest is not None and self.newest[0] == session and req.seq <= self.newest[1].seq:
            self.n_ignored += 1
            return False
        g = np.asarray(req.gyro_drift_b, float)
        if not np.all(np.isfinite(g)):
            self.n_ignored += 1
            return False
        self.newest = (session, req)
        return True

    def before_sample(self, t_ns: int) -> np.ndarray | None:
        """The drift increment to apply from this sample on (None: nothing new)."""
        if self.newest is None:
            return None
        session, req = self.newest
        if (session, req.seq) == self.applied_id or int(t_ns) < int(req.t_apply_ns):
            return None
        g = np.asarray(req.gyro_drift_b, float).copy()
        delta = g - self.applied_g
        self.previous = self.echo()
        self.applied_g = g
        self.applied_id = (session, req.seq)
        self.session, self.seq, self.t_from_ns = session, int(req.seq), int(t_ns)
        self.n_applied += 1
        return delta

    def on_reset(self, t_ns: int) -> None:
        """The primary forgot its compensation (reset): nothing applied from ``t_ns`` on; the newest
        request is applied again from its ``t_apply_ns``."""
        self.previous = self.echo()
        self.applied_g = np.zeros(3)
        self.applied_id = None
        self.seq, self.t_from_ns = 0, int(t_ns)

    def echo(self) -> FeedbackEcho:
        """What is applied now (re-sent periodically: idempotent on the secondary side)."""
        prev = self.previous
        if prev is not None:
            prev = FeedbackEcho(prev.session, prev.seq, prev.t_from_ns, prev.gyro_drift_b,
                                prev.accel_bias_b)          # one step of history, not a chain
        return FeedbackEcho(self.session, self.seq, self.t_from_ns, self.applied_g.copy(), np.zeros(3),
                            prev)


def echo_seq_for(echo: FeedbackEcho, session: str) -> int:
    """The ``seq`` to pass to :meth:`SecondaryProcessor.add_primary_echo`: an echo of another session
    carries true totals but acknowledges none of this session's requests (0)."""
    return echo.seq if echo.session == session else 0


def feed_echo(sec, echo: FeedbackEcho, session: str) -> int:
    """Give ``echo`` to a :class:`SecondaryProcessor`; returns the number of steps fed.

    The previous step is fed first only when the secondary does not know it yet (its echo was lost):
    feeding a known older step would replace the newer entry and make the current one look late.
    """
    steps = [echo]
    prev = echo.previous
    if prev is not None:
        known_g, _ = sec.coupling.applied_at(int(prev.t_from_ns))
        if np.any(np.asarray(known_g) != prev.gyro_drift_b) or prev.t_from_ns > sec.coupling.newest_from_ns():
            steps = [prev, echo]
    for st in steps:
        sec.add_primary_echo(echo_seq_for(st, session), st.t_from_ns, st.gyro_drift_b, st.accel_bias_b)
    return len(steps)


def is_finite_echo(echo: FeedbackEcho) -> bool:
    return all(math.isfinite(float(x)) for x in np.concatenate([echo.gyro_drift_b, echo.accel_bias_b]))
