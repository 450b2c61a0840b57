"""Faults the nodes flagged, read back from the ``/diagnostics`` a run recorded (for the report).

Both nodes publish a ``DiagnosticArray`` once a second, stamped with the data time of their newest
input (the IMU stamp), so the events line up with the navigation outputs. A status at level WARN or
ERROR whose message is ``'input faults: a, b'`` names the faults with an event in the last 10 s
(:meth:`~limu_damping.core.common.burst_log.BurstLog.recent`); other WARN messages (``aligning ...``,
``waiting for attitude ...``) are states, reported under their own text. :func:`fault_events` turns
the sequence of reports into one :class:`FaultEvent` per node, kind and contiguous stretch of
reports naming it. Resolution: a report a second, and a fault stays named for 10 s after its last
event, so ``end_s`` is late by up to that much (``t_last_report_ns`` - 10 s is the last event, at
the earliest).

Pure: reads a :class:`~limu_damping.io.bag.BagReader`; no rclpy.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

from limu_damping.core.input.health import diagnostic_level

__all__ = ['FaultEvent', 'fault_events', 'parse_status', 'events_from_reports', 'FAULT_PREFIX',
           'MERGE_GAP_NS']

#: The message prefix of a status that names input faults (core.input_health.diagnostic_message).
FAULT_PREFIX = 'input faults: '
#: Reports naming the same fault further apart than this start a new event (reports come at 1 Hz).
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


def events_from_reports(reports) -> list[FaultEvent]:
    """Group ``(t_ns, node, level_name, message)`` reports (any order) into :class:`FaultEvent` s:
    OK reports are skipped; a kind reported again within :data:`MERGE_GAP_NS` continues its event."""
    open_: dict[tuple[str, str], FaultEvent] = {}
    done: list[FaultEvent] = []
    rank = {'WARN': 1, 'ERROR': 2, 'STALE': 3}
    for t_ns, node, level, message in sorted(reports, key=lambda r: r[0]):
        if level == 'OK':
            continue
        faults = message.startswith(FAULT_PREFIX)
        for kind in parse_status(message):
            # one status names several faults at the level of the worst: give each its own
            level_k = diagnostic_level([kind]) if faults else level
            key = (node, kind)
            ev = open_.get(key)
            if ev is not None and t_ns - ev.t_last_report_ns <= MERGE_GAP_NS:
                ev.t_last_report_ns = int(t_ns)
                ev.reports += 1
                if rank.get(level_k, 0) > rank.get(ev.level, 0):
                    ev.level = level_k
                continue
            if ev is not None:
                done.append(ev)
            open_[key] = FaultEvent(node, kind, level_k, int(t_ns), int(t_ns), 1)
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
