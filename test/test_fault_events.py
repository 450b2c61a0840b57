"""Faults the nodes flagged, read back from a recorded /diagnostics, in the metrics and the report."""
from __future__ import annotations

import numpy as np

from limu_damping.core.input.health import diagnostic_level, diagnostic_message
from limu_damping.io.bag import BagReader, BagWriter
from limu_damping.offline.fault_events import MERGE_GAP_NS, events_from_reports, fault_events, parse_status
from limu_damping.offline.report import build_report

NS = 1_000_000_000
SEC = 'secondary_processing: navigation'
PRI = 'primary_processing: gyro channels'


def test_parse_status_uses_the_nodes_message_format():
    msg = diagnostic_message(['gap', 'spike'])
    assert parse_status(msg) == ['gap', 'spike']
    assert parse_status('aligning (stationary levelling + gyrocompassing)') == [
        'aligning (stationary levelling + gyrocompassing)']
    assert parse_status('') == []


def test_events_group_merge_split_and_take_the_highest_level():
    reports = []
    # secondary: gps_outlier named at 10..14 s, then again at 30 s (a new event: > 3 s apart)
    for t in range(10, 15):
        reports.append((t * NS, SEC, 'WARN', diagnostic_message(['gps_outlier'])))
    reports.append((30 * NS, SEC, 'WARN', diagnostic_message(['gps_outlier'])))
    # primary: gap at 20..22 s, with stuck_axis (an ERROR kind) joining at 21 s
    reports.append((20 * NS, PRI, 'WARN', diagnostic_message(['gap'])))
    reports.append((21 * NS, PRI, diagnostic_level(['gap', 'stuck_axis']),
                    diagnostic_message(['gap', 'stuck_axis'])))
    reports.append((22 * NS, PRI, 'WARN', diagnostic_message(['gap'])))
    reports += [(t * NS, PRI, 'OK', 'processing') for t in range(0, 40, 5)]
    ev = events_from_reports(reversed(reports))         # any order in
    got = [(e.node, e.kind, e.level, e.t_first_report_ns // NS, e.t_last_report_ns // NS, e.reports)
           for e in ev]
    assert got == [(SEC, 'gps_outlier', 'WARN', 10, 14, 5),
                   (PRI, 'gap', 'WARN', 20, 22, 3),
                   (PRI, 'stuck_axis', 'ERROR', 21, 21, 1),
                   (SEC, 'gps_outlier', 'WARN', 30, 30, 1)]
    assert diagnostic_level(['gap', 'stuck_axis']) == 'ERROR'
    # exactly the merge gap still merges
    ev = events_from_reports([(0, SEC, 'WARN', 'input faults: gap'),
                              (MERGE_GAP_NS, SEC, 'WARN', 'input faults: gap')])
    assert len(ev) == 1 and ev[0].reports == 2


def _diag_bag(path, t_start_s=100):
    """A bag with 1 Hz diagnostics of both nodes: a gap fault 5..7 s, a GPS outage 20..29 s."""
    with BagWriter(path) as w:
        w.write_imu(np.array([t_start_s * NS]), np.zeros((1, 3)), np.zeros((1, 3)))
        w.write_diagnostics(0, [{'name': SEC, 'level': 1, 'message': 'no input yet'}])  # skipped
        for k in range(40):
            t = (t_start_s + k) * NS
            sec_msg = ('input faults: gps_outage' if 20 <= k < 30 else 'navigating (full, loose)')
            pri = ('input faults: gap' if 5 <= k <= 7 else 'processing')
            w.write_diagnostics(t, [{'name': PRI, 'level': 1 if 5 <= k <= 7 else 0,
                                     'message': pri, 'values': {'samples_in': k}}])
            w.write_diagnostics(t, [{'name': SEC, 'level': 1 if 20 <= k < 30 else 0,
                                     'message': sec_msg}])


def test_fault_events_from_a_bag_and_the_report_table(tmp_path):
    bag = tmp_path / 'run'
    _diag_bag(bag)
    with BagReader(bag) as r:
        ev = fault_events(r)
        t0 = r.start_ns
    rows = [e.as_row(t0) for e in ev]
    # the stamp-0 report (a node without input yet) is skipped, but it is a record at t = 0: the
    # bag starts there and the row times are the stamps in s
    assert [(x['node'], x['kind'], x['level'], x['reports']) for x in rows] == [
        (PRI, 'gap', 'WARN', 3), (SEC, 'gps_outage', 'WARN', 10)]
    assert (ev[0].t_first_report_ns, ev[0].t_last_report_ns) == (105 * NS, 107 * NS)
    assert (ev[1].t_first_report_ns, ev[1].t_last_report_ns) == (120 * NS, 129 * NS)
    assert rows[0]['start_s'] == (105 * NS - t0) * 1e-9

    metrics = {'faults.flagged': len(rows), 'faults.events': rows}
    md = build_report(metrics, {}, {}, []).to_markdown()
    assert '# Faults flagged by the nodes' in md
    assert '| primary_processing: gyro channels | gap | WARN |' in md
    assert 'gps_outage' in md
    # the event list is a table of its own, not a metric row
    assert 'faults.events' not in md
    md = build_report({'faults.flagged': 0, 'faults.events': []}, {}, {}, []).to_markdown()
    assert 'no node reported a fault' in md


def test_no_diagnostics_topic_gives_no_events(tmp_path):
    bag = tmp_path / 'plain'
    with BagWriter(bag) as w:
        w.write_imu(np.array([NS]), np.zeros((1, 3)), np.zeros((1, 3)))
    with BagReader(bag) as r:
        assert fault_events(r) == []


def test_report_lists_the_input_checks_process_counted():
    processing = {'input_checks': {'primary': {'wrong_frame_id': 200, 'gap': 0},
                                   'secondary': {'gps_late': 4}}}
    md = build_report({}, {}, processing, []).to_markdown()
    assert '# Input checks (limu-damping process)' in md
    assert '| primary | wrong_frame_id | 200 |' in md and '| secondary | gps_late | 4 |' in md
    assert '| gap |' not in md                      # zero counts are not listed
    md = build_report({}, {}, {'input_checks': {'primary': {'gap': 0}}}, []).to_markdown()
    assert 'Every input message passed' in md


def test_a_fast_replay_reports_one_state_as_one_stretch():
    """A live run replayed at ~7x: a report a second of wall time is one every ~7 s of data time.
    Six consecutive 'aligning' reports are one stretch; an OK report or another state of the same
    node ends it; a silence longer than 3 report intervals ends it too; another node's reports do
    not."""
    aligning = 'aligning (stationary levelling + gyrocompassing)'
    reports = [(t * NS, SEC, 'WARN', aligning) for t in range(0, 42, 7)]               # 0..35
    reports += [(t * NS, PRI, 'OK', 'processing') for t in range(1, 120, 7)]
    reports += [(t * NS, SEC, 'OK', 'navigating (full, loose)') for t in (42, 49)]
    reports += [(t * NS, SEC, 'WARN', diagnostic_message(['gps_outage'])) for t in (56, 63, 70)]
    reports += [(77 * NS, SEC, 'WARN', diagnostic_message(['gps_outlier']))]
    reports += [(84 * NS, SEC, 'WARN', diagnostic_message(['gps_outage']))]           # new stretch
    reports += [(200 * NS, SEC, 'WARN', diagnostic_message(['gps_outage']))]        # after silence
    got = [(e.kind, e.t_first_report_ns // NS, e.t_last_report_ns // NS, e.reports)
           for e in events_from_reports(reports)]
    assert got == [(aligning, 0, 35, 6), ('gps_outage', 56, 70, 3), ('gps_outlier', 77, 77, 1),
                   ('gps_outage', 84, 84, 1), ('gps_outage', 200, 200, 1)]
