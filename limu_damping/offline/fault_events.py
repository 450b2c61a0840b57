"""Faults the nodes flagged, read back from the ``/diagnostics`` a run recorded (for the report).

Both nodes publish a ``DiagnosticArray`` once a second, stamped with the data time of their newest
input (the IMU stamp), so the events line up with the navigation outputs. A status at level WARN or
ERROR whose message is ``'input faults: a, b'`` names the faults with an event in the last 10 s
(:meth:`~limu_damping.core.common.burst_log.BurstLog.recent`); other WARN messages (``aligning ...``,
``waiting for attitude ...``) are states, reported under their own text. :func:`fault_events` turns
the sequence of reports into one :class:`FaultEvent` per node, kind and stretch of consecutive
reports of that node naming it (a fast replay spaces the reports seconds apart in data time; they
still make one stretch). Resolution: a report a second, and a fault stays named for 10 s after
its last event, so ``end_s`` is late by up to that much (``t_last_report_ns`` - 10 s is the last
event, at the earliest).

Pure: reads a :class:`~limu_damping.io.bag.BagReader`; no rclpy.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from limu_damping.core.input.health import diagnostic_level

__all__ = ['FaultEvent', 'fault_events', 'parse_status', 'events_from_reports', 'FAULT_PREFIX',
           'MERGE_GAP_NS']

#: The message prefix of a status that names input faults (core.input_health.diagnostic_message).
FAULT_PREFIX = 'input faults: '
#: A node silent for longer than this (and than 3 of its median report intervals) ends its
#: stretches (reports come at 1 Hz of wall time).
MERGE_GAP_NS = 3_000_000_000
_LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}


@dataclass
class FaultEvent:
    """A stretch of ``/diagnostics`` reports of one node naming one fault (or non-OK state)."""

    node: str          # DiagnosticStatus.name, e.g. 'secondary_processing: navigation'
    kind: str          # fault name ('gap', 'gps_outlier', ...) or the state message ('aligning ...')
    level: str         # WARN or ERROR: the fault's own level (input_health.ERROR_KINDS), else the
                       # highest level of the status over the stretch
    t_first_report_ns: int
    t_last_report_ns: int
    reports: int

    def as_row(self, t0_ns: int = 0) -> dict:
        """JSON-friendly dict with times in s from ``t0_ns``."""
        d = asdict(self)
        d['start_s'] = round((self.t_first_report_ns - t0_ns) * 1e-9, 3)
        d['end_s'] = round((self.t_last_report_ns - t0_ns) * 1e-9, 3)
        return d


def _level_name(level) -> str:
    if isinstance(level, (bytes, bytearray)):
        level = level[0] if level else 0
    return _LEVELS.get(int(level), str(level))


def parse_status(message: str) -> list[str]:
    """The fault kinds of a status message (``'input faults: a, b'`` -> ``['a', 'b']``), or the
    message itself for any other non-OK status."""
    if message.startswith(FAULT_PREFIX):
        return [k.strip() for k in message[len(FAULT_PREFIX):].split(',') if k.strip()]
    return [message.strip()] if message.strip() else []


def _break_gaps(reports) -> dict[str, int]:
    """Per node: a silence between two of its reports longer than this ends a stretch: three of
    its median report intervals (in data time, which a fast replay stretches: a report a second of
    wall time is one every few seconds of data), at least :data:`MERGE_GAP_NS`."""
    times: dict[str, list[int]] = {}
    for t_ns, node, _, _ in reports:
        times.setdefault(node, []).append(int(t_ns))
    out = {}
    for node, ts in times.items():
        d = np.diff(np.unique(ts))
        out[node] = max(MERGE_GAP_NS, int(3 * np.median(d))) if d.size else MERGE_GAP_NS
    return out


def events_from_reports(reports) -> list[FaultEvent]:
    """Group ``(t_ns, node, level_name, message)`` reports (any order) into :class:`FaultEvent` s:
    one per node, kind and stretch of consecutive reports of that node naming the kind. A report of
    the node that does not name it (OK or another state) ends the stretch, and so does a silence of
    the node longer than :func:`_break_gaps` says."""
    reports = sorted(reports, key=lambda r: r[0])
    gap = _break_gaps(reports)
    open_: dict[tuple[str, str], FaultEvent] = {}
    last_report: dict[str, int] = {}
    done: list[FaultEvent] = []
    rank = {'WARN': 1, 'ERROR': 2, 'STALE': 3}
    for t_ns, node, level, message in reports:
        t_ns = int(t_ns)
        silent = node in last_report and t_ns - last_report[node] > gap[node]
        last_report[node] = t_ns
        faults = message.startswith(FAULT_PREFIX)
        kinds = [] if level == 'OK' else parse_status(message)
        for key in [k for k in open_ if k[0] == node and (k[1] not in kinds or silent)]:
            done.append(open_.pop(key))
        for kind in kinds:
            # one status names several faults at the level of the worst: give each its own
            level_k = diagnostic_level([kind]) if faults else level
            ev = open_.get((node, kind))
            if ev is None:
                open_[(node, kind)] = FaultEvent(node, kind, level_k, t_ns, t_ns, 1)
                continue
            ev.t_last_report_ns = t_ns
            ev.reports += 1
            if rank.get(level_k, 0) > rank.get(ev.level, 0):
                ev.level = level_k
    done.extend(open_.values())
    return sorted(done, key=lambda e: (e.t_first_report_ns, e.node, e.kind))


def fault_events(reader, topic: str = '/diagnostics') -> list[FaultEvent]:
    """The :class:`FaultEvent` s of the ``/diagnostics`` recorded in a bag (``[]`` when it has none).

    Reports stamped 0 (a node that had no input yet) are skipped: they have no place on the data's
    time line."""
    if topic not in reader.topics:
        return []
    reports = []
    for _, _, msg in reader.messages([topic]):
        t_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        if t_ns == 0:
            continue
        for st in msg.status:
            reports.append((t_ns, str(st.name), _level_name(st.level), str(st.message)))
    return events_from_reports(reports)
