"""Tight coupling between the two levels: the cumulative, idempotent feedback exchange.

The algorithm: docs/algorithms.md, Tight coupling.

One protocol, both ends: the messages (:class:`FeedbackRequest`, :class:`FeedbackEcho`), the
secondary's end (:class:`CouplingLedger`, owned by
:class:`~limu_damping.core.secondary.processor.SecondaryProcessor` as ``coupling``) and the primary's
end (:class:`PrimaryFeedback`, driven per sample by the primary node). The wire form of the messages
is :mod:`limu_damping.nodes.feedback`.

The secondary level estimates the stream's gyro drift and accelerometer bias ``b_hat``; with tight
coupling it also sends them to the primary level, which compensates at the sensor level. The exchange
is *cumulative and idempotent*:

* a :class:`FeedbackRequest` carries the total ``b_hat`` (not an increment), a sequence number and
  ``t_apply_ns``, a stamp ahead of the processed IMU;
* the primary (:class:`PrimaryFeedback`) applies the newest request it has from its first sample
  with stamp ``>= t_apply_ns`` and echoes ``(seq, t_from_ns, applied totals)`` with the step before
  (so one lost echo loses nothing), at once and periodically;
* the secondary (:class:`CouplingLedger`) keeps the echoed steps, so that for every sample the SINS
  subtracts ``b_hat - b_applied_by_primary(t)``: a correction is never applied twice and never lost
  whatever the latency. Samples with stamps ``>= t_apply_ns`` of an un-echoed request are held until
  the echo (or ``feedback_timeout_s`` of IMU data, after which the previous value is assumed); an echo
  that arrives for samples already processed is reconciled by the processor (it rotates the SINS by
  what the primary removed in addition: ``late_echo_fixups``). After a restart of either side the
  echo (the primary re-echoes its state periodically) re-establishes what is applied. ``session``
identifies one run of the secondary: a restarted secondary (``seq`` from 1 again) is obeyed, and an
echo of an older session acknowledges none of the new session's requests.

Across a backwards time jump (looped bag) both levels reset: the primary's jump threshold
(``time_jump_back_s``, 0.5 s by default) must not exceed the secondary's (:data:`JUMP_BACK_NS`, 1 s)
so that it resets on every jump the secondary resets on. The echoes of the previous pass describe stamps
of the previous pass, which the new pass repeats: :meth:`CouplingLedger.reset` forgets them and assumes
what a reset primary applies (nothing, until the next request), and the primary's reset echo
("nothing from the jump stamp on") confirms it. That echo may overtake the jumped IMU: an echo of
zero totals from more than :data:`JUMP_BACK_NS` behind the processed IMU is such a one (or a stale
start-up echo) and leaves the previous pass alone (``echo_skipped_jump``) instead of being reconciled into
it (:meth:`CouplingLedger.is_jump_echo`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ['FeedbackRequest', 'FeedbackEcho', 'CouplingLedger', 'PrimaryFeedback', 'JUMP_BACK_NS']

#: A stamp this far behind the newest one is a backwards time jump (looped bag): both levels reset.
JUMP_BACK_NS = 1_000_000_000


@dataclass
class FeedbackRequest:
    """Cumulative sensor-error feedback to the primary level (tight coupling). With
    ``gyro_sigma_b`` (rad/s per axis, the secondary's gyro-bias sigma) the primary takes what it has
    not applied yet as an observation of its drift filters (``feedback_fusion: filter``), else it
    compensates it as sent, outside its filters."""

    seq: int
    t_apply_ns: int
    gyro_drift_b: np.ndarray
    accel_bias_b: np.ndarray
    gyro_sigma_b: np.ndarray | None = None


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
        """Oldest first."""
        return ([self.previous] if self.previous is not None else []) + [self]

    def seq_for(self, session: str) -> int:
        """The ``seq`` this echo acknowledges for the secondary's ``session``: an echo of another
        session carries true totals but acknowledges none of this session's requests (0)."""
        return self.seq if self.session == session else 0


def _nothing_applied() -> list:
    """What a fresh (or reset) primary applies: nothing, for every stamp."""
    return [(-(2 ** 62), 0, np.zeros(3), np.zeros(3))]


class CouplingLedger:
    """The secondary's end of the exchange: the requests it sends, the primary's echoed steps, and
    the rule that holds IMU samples an un-echoed request may concern.

    Parameters
    ----------
    config : CouplingConfig
        :class:`limu_damping.params.secondary.CouplingConfig`; ``mode = 'loose'`` makes the ledger
        inert (no requests, nothing held, nothing applied by the primary).
    counts : dict
        The processor's counters (``feedback_timeouts`` is counted here).
    """

    def __init__(self, config, counts: dict):
        self.config = config
        self.tight = config.mode == 'tight'
        self._counts = counts
        self._timeout_ns = int(config.feedback_timeout_s * 1e9)
        self.seq = 0
        self._next_request_ns: int | None = None
        self.pending: FeedbackRequest | None = None
        self._steps = _nothing_applied()          # [(t_from_ns, seq, b_g, b_a)], t_from increasing
        self._echo_seen = not self.tight

    def reset(self) -> None:
        """Backwards time jump: the primary resets too and applies nothing until the next request
        (module docstring). The sequence number keeps counting (the primary obeys only newer
        requests of this session)."""
        self._next_request_ns = None
        self.pending = None
        self._steps = _nothing_applied()

    # -- what the primary applied --------------------------------------------------------------------
    def applied_at(self, t_ns: int):
        """``(gyro_drift_b, accel_bias_b)`` totals the primary applied to its sample stamped ``t_ns``."""
        g, a = self._steps[0][2], self._steps[0][3]
        for t_from, _, gg, aa in self._steps:
            if t_from <= t_ns:
                g, a = gg, aa
        return g, a

    def newest_from_ns(self) -> int:
        """``t_from_ns`` of the newest echoed step."""
        return int(self._steps[-1][0]) if self._steps else -(2 ** 62)

    @staticmethod
    def is_jump_echo(t_from_ns: int, gyro_drift_b, accel_bias_b, t_last_ns: int | None) -> bool:
        """An echo of "nothing applied" from well before the processed IMU ``t_last_ns``: the primary
        reset on a backwards jump not yet seen here, or a stale start-up echo (superseded)."""
        return (t_last_ns is not None and int(t_from_ns) < t_last_ns - JUMP_BACK_NS
                and not np.any(gyro_drift_b) and not np.any(accel_bias_b))

    def steps_to_feed(self, echo: FeedbackEcho) -> list[FeedbackEcho]:
        """The steps of ``echo`` to record, oldest first: its previous step only when it is not
        known yet (its echo was lost); recording a known older step would replace the newer entry
        and make the current one look late."""
        prev = echo.previous
        if prev is not None:
            known_g, _ = self.applied_at(int(prev.t_from_ns))
            if np.any(np.asarray(known_g) != prev.gyro_drift_b) or prev.t_from_ns > self.newest_from_ns():
                return [prev, echo]
        return [echo]

    def record_echo(self, seq: int, t_from_ns: int, gyro_drift_b, accel_bias_b) -> None:
        """The primary applied these totals from ``t_from_ns`` on (replaces later steps)."""
        t_from_ns = int(t_from_ns)
        self._steps = ([e for e in self._steps if e[0] < t_from_ns]
                       + [(t_from_ns, int(seq), gyro_drift_b, accel_bias_b)])
        self._echo_seen = True
        if self.pending is not None and seq >= self.pending.seq:
            self.pending = None

    # -- requests --------------------------------------------------------------------------------
    def request(self, t_last_ns: int, gyro_drift_b, accel_bias_b,
                gyro_sigma_b=None) -> FeedbackRequest | None:
        """A new cumulative request when one is due at processed stamp ``t_last_ns`` (else None);
        ``gyro_sigma_b`` is sent with ``fusion: filter`` only."""
        if not self.tight:
            return None
        due = self._next_request_ns
        if due is not None and t_last_ns < due:
            return None
        self._next_request_ns = t_last_ns + int(self.config.feedback_period_s * 1e9)
        self.seq += 1
        sigma = (np.asarray(gyro_sigma_b, float).copy()
                 if gyro_sigma_b is not None and self.config.fusion == 'filter' else None)
        req = FeedbackRequest(self.seq, t_last_ns + int(self.config.feedback_latency_s * 1e9),
                              gyro_drift_b, accel_bias_b, sigma)
        self.pending = req
        return req

    def hold_limit(self, first_ns: int, newest_ns: int, limit_ns: int) -> int | None:
        """The newest stamp that may be processed given buffered IMU stamps ``first_ns`` ..
        ``newest_ns`` and the lag limit ``limit_ns``; None: nothing yet (waiting for the first echo)."""
        if not self.tight:
            return limit_ns
        if not self._echo_seen:
            if newest_ns - first_ns < self._timeout_ns:
                return None
            self._echo_seen = True
            self._counts['feedback_timeouts'] += 1
        req = self.pending
        if req is not None:
            if newest_ns - req.t_apply_ns < self._timeout_ns:
                limit_ns = min(limit_ns, req.t_apply_ns - 1)
            else:
                self.pending = None
                self._counts['feedback_timeouts'] += 1
        return limit_ns


class PrimaryFeedback:
    """The primary's end: keep the newest request, apply it from the first sample with stamp
    ``>= t_apply_ns`` (``delta = total - applied``), and describe what is applied for the echo.

    Usage per sample (before :meth:`PrimaryProcessor.process` of that sample)::

        if fb.apply(proc, t_ns):
            ...                                  # publish fb.echo() at once

    or per block: :meth:`process_block`. A request with ``gyro_sigma_b`` is an observation of the
    primary's drift filters (:meth:`PrimaryProcessor.observe_drift`): what it has not applied yet is
    the drift the secondary still sees in the corrected stream; the filters fuse it and compensate
    what the damping asks for, and that is what the echo reports as applied (the secondary's SINS
    keeps subtracting the rest). Without it the request is compensated as sent
    (:meth:`PrimaryProcessor.apply_external_drift`).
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
        if not np.all(np.isfinite(g)) or (req.gyro_sigma_b is not None
                                          and not np.all(np.asarray(req.gyro_sigma_b) >= 0.0)):
            self.n_ignored += 1
            return False
        self.newest = (session, req)
        return True

    def _due(self, t_ns: int) -> FeedbackRequest | None:
        """The kept request if it takes effect at the sample stamped ``t_ns``."""
        if self.newest is None:
            return None
        session, req = self.newest
        if (session, req.seq) == self.applied_id or int(t_ns) < int(req.t_apply_ns):
            return None
        return req

    def _commit(self, t_ns: int, applied_g: np.ndarray) -> None:
        session, req = self.newest
        self.previous = self.echo()
        self.applied_g = applied_g
        self.applied_id = (session, req.seq)
        self.session, self.seq, self.t_from_ns = session, int(req.seq), int(t_ns)
        self.n_applied += 1

    def before_sample(self, t_ns: int) -> np.ndarray | None:
        """The drift increment to apply from this sample on, compensated as sent (None: nothing
        new); :meth:`apply` also takes a request with a sigma."""
        req = self._due(t_ns)
        if req is None:
            return None
        g = np.asarray(req.gyro_drift_b, float).copy()
        delta = g - self.applied_g
        self._commit(t_ns, g)
        return delta

    def apply(self, proc, t_ns: int) -> bool:
        """Apply the kept request to ``proc`` (a PrimaryProcessor) from the sample stamped ``t_ns``
        if it takes effect there; True: a new step is applied (publish :meth:`echo`)."""
        req = self._due(t_ns)
        if req is None:
            return False
        if req.gyro_sigma_b is None:
            proc.apply_external_drift(self.before_sample(t_ns))
            return True
        residual = np.asarray(req.gyro_drift_b, float) - self.applied_g
        taken = proc.observe_drift(residual, np.asarray(req.gyro_sigma_b, float))
        self._commit(t_ns, self.applied_g + taken)
        return True

    def process_block(self, proc, t_ns, dtheta_b, dv_b) -> list:
        """:meth:`before_sample` for a block of samples: ``proc`` (a
        :class:`~limu_damping.core.primary.processor.PrimaryProcessor`) processes the block split at
        the kept request's ``t_apply_ns``, so that the first sample at or after it gets the new
        totals, as the per-sample rule gives (a tool or test feeding the core in blocks).

        Returns ``[(applied, out), ...]`` per part of the block, in order: ``applied`` is
        ``(t_from_ns, applied totals)`` when a correction took effect at the part's first sample (at
        most once per block; publish :meth:`echo` then), else None; ``out`` the primary's output.
        """
        t_ns = np.asarray(t_ns)
        cut = t_ns.size
        if self.newest is not None and (self.newest[0], self.newest[1].seq) != self.applied_id:
            cut = int(np.searchsorted(t_ns, self.newest[1].t_apply_ns, side='left'))
        parts = []
        for lo, hi in ((0, cut), (cut, t_ns.size)):
            if hi <= lo:
                continue
            applied = None
            if self.apply(proc, int(t_ns[lo])):
                applied = (int(t_ns[lo]), self.applied_g.copy())
            parts.append((applied, proc.process(t_ns[lo:hi], dtheta_b[lo:hi], dv_b[lo:hi])))
        return parts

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
