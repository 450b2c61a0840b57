"""The two levels as one closed loop over a bag (``secondary.coupling: tight`` in ``limu-damping process``).

The nodes exchange the tight-coupling messages (:mod:`limu_damping.core.common.coupling`) while
both run; offline the same core objects run interleaved, block by block, with zero latency:

1. the primary (:class:`~limu_damping.core.primary.processor.PrimaryProcessor` behind
   :meth:`PrimaryFeedback.process_block`, which splits a block at a request's ``t_apply_ns``)
   processes one block of the released raw IMU;
2. an echo of what it applied reaches the secondary at once (:meth:`SecondaryProcessor.add_echo`);
3. what the primary node publishes for the block (:func:`~limu_damping.core.input.path.\
primary_published`) goes through the secondary node's input path and into
   :meth:`SecondaryProcessor.add_imu`;
4. a request the secondary then has due (:meth:`SecondaryProcessor.feedback_request`) reaches the
   primary before its next block (:meth:`PrimaryFeedback.on_request`).

A backwards time jump (looped bag) is a block of its own, so that the primary's reset is followed by
:meth:`PrimaryFeedback.on_reset` and its echo, as the primary node does.

The GPS checks need the stamps the secondary accepts and when they arrive
(:meth:`GpsInputCheck.check_stream`), which a loop knows only as it runs. The primary's accepted
stamps do not depend on the feedback, and the secondary input path's value checks (saturated, stuck
axis) are not moved by a drift correction of a few deg/h, so the GPS is checked on the stamps of the
uncoupled pass (``predicted``) and added before the IMU, as in the loose run; the loop then checks
that its accepted stamps are those (:class:`TightLoopError` otherwise), so the loose and tight runs
see the same GPS and compare like for like.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from limu_damping.core.common.coupling import PrimaryFeedback
from limu_damping.core.input.path import Released, primary_published
from limu_damping.core.primary.attitude import fix_from_solution
from limu_damping.core.primary.processor import PrimaryProcessor

__all__ = ['TightLoopError', 'TightResult', 'run_tight', 'SESSION', 'block_bounds']

#: the secondary's session name in the loop (one run, one session)
SESSION = 'process'
#: samples per block: at 1 kHz 0.1 s, half the default ``feedback_latency_s``, so a request's
#: ``t_apply_ns`` lies ahead of the block the primary processes next
BLOCK_S = 0.1


class TightLoopError(RuntimeError):
    """The loop's secondary accepted other IMU stamps than the uncoupled pass predicted."""


@dataclass
class TightResult:
    """What the loop produced: the primary's outputs per part (``outputs``: PrimaryOutput list),
    the secondary processor after :meth:`flush`, the samples it received (``received``: Released
    with the stamps and rates, ``received_log_ns``: log time of the raw message behind each), the
    secondary input path's counts, and the applied steps ``history`` [(t_from_ns, totals rad/s)]."""

    outputs: list
    primary: PrimaryProcessor
    feedback: PrimaryFeedback
    secondary: object
    received: Released
    received_log_ns: np.ndarray
    path_counts: dict
    history: list


def block_bounds(t_ns: np.ndarray, block: int, jump_back_ns: int) -> list[tuple[int, int]]:
    """``[(lo, hi)]`` blocks of at most ``block`` samples over stamps ``t_ns``; a sample stamped
    more than ``jump_back_ns`` before its predecessor is a block of one (the primary resets there)."""
    n = int(t_ns.size)
    jumps = (np.flatnonzero(np.diff(t_ns) < -jump_back_ns) + 1).tolist() if n > 1 else []
    edges = sorted(set(list(range(0, n, block)) + jumps + [j + 1 for j in jumps if j + 1 < n]))
    edges.append(n)
    return [(lo, hi) for lo, hi in zip(edges[:-1], edges[1:]) if hi > lo]


def _slice(rel: Released, lo: int, hi: int) -> Released:
    return Released(rel.t_ns[lo:hi], rel.dt_ns[lo:hi], rel.rate_b[lo:hi], rel.accel_b[lo:hi],
                    rel.index[lo:hi], rel.arrival[lo:hi])


def run_tight(primary_config, sec, sec_path, released: Released, dtheta_b, dv_b, log_ns,
              predicted_t_ns, block: int, jump_back_ns: int, progress=None,
              attitude_link: bool = False) -> TightResult:
    """The closed loop over the primary's released raw IMU ``released`` (increments ``dtheta_b``,
    ``dv_b``; ``log_ns``: the log time of each released sample's arrival) into the secondary
    ``sec`` (a :class:`SecondaryProcessor` with tight coupling, its GPS already added) through its
    input path ``sec_path``; ``predicted_t_ns``: the stamps the secondary's input path accepted in
    the uncoupled pass (the GPS was checked on them). ``attitude_link`` (the primary's
    ``attitude_from_secondary``): after each block the secondary's newest navigation solution
    reaches the primary as an attitude fix (:func:`fix_from_solution`), as its odometry and fix
    reach the primary node."""
    proc = PrimaryProcessor(primary_config)
    pf = PrimaryFeedback()
    fix_ns = None                                    # the newest solution already sent as a fix
    sec.add_echo(pf.echo(), SESSION)                 # the primary's start-up echo: nothing applied
    outputs, history = [], []
    got_t, got_dt, got_w, got_a, got_log = [], [], [], [], []
    for lo, hi in block_bounds(released.t_ns, block, jump_back_ns):
        resets = proc.n_resets
        parts = pf.process_block(proc, released.t_ns[lo:hi], dtheta_b[lo:hi], dv_b[lo:hi])
        if proc.n_resets != resets:                  # a backwards jump: the reset forgot the feedback
            pf.on_reset(int(released.t_ns[lo]))
            sec.add_echo(pf.echo(), SESSION)
        for applied, out in parts:
            if applied is not None:
                history.append(applied)
                sec.add_echo(pf.echo(), SESSION)
            outputs.append(out)
        t_b = np.concatenate([o.t_ns for o in (p[1] for p in parts)]).astype(np.int64)
        th_b = np.concatenate([o.dtheta_b for o in (p[1] for p in parts)]).reshape(-1, 3)
        t_c, rate_c, accel_c, src, _ = primary_published(t_b, th_b, _slice(released, lo, hi))
        rel = sec_path.process(t_c, rate_c, accel_c)
        if len(rel):
            d_th, d_v = rel.increments()
            sec.add_imu(rel.t_ns, d_th, d_v)
            got_t.append(rel.t_ns)
            got_dt.append(rel.dt_ns)
            got_w.append(rel.rate_b)
            got_a.append(rel.accel_b)
            got_log.append(np.asarray(log_ns[lo:hi], np.int64)[src[rel.arrival]])
        if attitude_link:
            nav = sec.newest_output()
            if nav is not None and nav[0] != fix_ns:
                fix_ns = nav[0]
                proc.add_attitude_fix(fix_from_solution(*nav))
        req = sec.feedback_request()
        if req is not None:
            pf.on_request(SESSION, req)
        if progress is not None:
            progress.update(hi - lo)
    sec_path.finish()
    sec.flush()
    cat = (lambda xs, shape, dt=float: np.concatenate(xs) if xs  # noqa: E731
           else np.zeros(shape, dt))
    t_got = cat(got_t, (0,), np.int64)
    if not np.array_equal(t_got, np.asarray(predicted_t_ns, np.int64)):
        raise TightLoopError(
            f'tight loop: the secondary accepted {t_got.size} IMU samples, the uncoupled pass '
            f'{np.asarray(predicted_t_ns).size}: a feedback step changed an input check, so the GPS '
            'checks made on the uncoupled stamps do not hold (--set secondary.coupling=loose)')
    received = Released(t_got, cat(got_dt, (0,), np.int64), cat(got_w, (0, 3)), cat(got_a, (0, 3)),
                        np.arange(t_got.size), np.arange(t_got.size))
    return TightResult(outputs, proc, pf, sec, received, cat(got_log, (0,), np.int64),
                       dict(sec_path.counts), history)
