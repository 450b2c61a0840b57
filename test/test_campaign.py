"""``limu-damping campaign``: SPEC validation (one line each, before any run), the smoke campaign's
table identical on 1 and 2 Dask workers, resume, failed runs, interruption."""
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from limu_damping.cli.main import main
from limu_damping.offline.campaign import executor as campaign_executor
from limu_damping.offline.campaign.ledger import Ledger
from limu_damping.offline.campaign.run import RUN_FOLDER, flatten_metrics
from limu_damping.offline.campaign.spec import plan_from_doc

REPO = Path(__file__).resolve().parents[1]
SMOKE = REPO / 'config' / 'campaigns' / 'smoke.yaml'

#: Runs of ~0.5 s: a 4 s static bench, primary level only.
TINY = """
name: tiny
scenarios:
  - name: bench
    scenario: static
    set: {simulator.duration_s: 4.0}
seeds: SEEDS
process: {secondary: false}
"""


def _spec(tmp_path, text, name='spec.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return path


def _err_lines(capsys):
    return [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]


def _table(out):
    return pq.read_table(out / 'results.parquet')


def _identical(a, b) -> bool:
    """Same schema and the same values bit for bit (NaN equal to NaN: repr-exact JSON)."""
    return a.schema.equals(b.schema) and json.dumps(a.to_pylist()) == json.dumps(b.to_pylist())


@pytest.fixture
def executed(monkeypatch):
    """Keys of the runs the serial executor actually runs."""
    keys = []
    real = campaign_executor.execute_run

    def counting(task):
        keys.append(task['key'])
        return real(task)
    monkeypatch.setattr(campaign_executor, 'execute_run', counting)
    return keys


# ----------------------------------------------------------------------------- bad input

BASE = """
scenarios: [{scenario: static, set: {simulator.duration_s: 4.0}}]
seeds: [1]
"""


@pytest.mark.parametrize('text, needle', [
    (BASE + 'grid: {primary.K_omeg: [0.5]}',
     "unknown parameter 'primary.K_omeg' (did you mean primary.K_omega?)"),
    (BASE + 'grid: {secondary.damping_lambda_pos: [0.5, 1.5]}',
     "parameter 'secondary.damping_lambda_pos' = 1.5 is outside [0.0, 1.0]"),
    (BASE + 'grid: {secondary.damping_mode: [full, fulll]}',
     "parameter 'secondary.damping_mode' = 'fulll' is not one of"),
    (BASE + 'grid: {mode: {p: {secondary.damping_lambda_att: 2.0}}}',
     "grid axis 'mode' label 'p': parameter 'secondary.damping_lambda_att' = 2.0 is outside"),
    (BASE + 'set: {K_omega: 0.5}', "parameter 'K_omega' must be addressed as simulator.NAME"),
    (BASE + 'set: {tertiary.x: 1}', "parameter 'tertiary.x' must be addressed as"),
    (BASE + 'grid: {simulator.gps_rate_hz: [0.3]}',
     "run scenario=static simulator.gps_rate_hz=0.3: parameter 'gps_rate_hz' = 0.3 must divide"),
    (BASE + 'grid: {simulator.seed: [1, 2]}', "simulator.seed is set by the SPEC key 'seeds'"),
    (BASE + 'grid: {mode: {a: {secondary.damping_mode: full}}, secondary.damping_mode: [full]}',
     "parameter 'secondary.damping_mode' is set by both axis 'mode' and axis"),
    (BASE + 'grids: {}', "unknown key 'grids' (did you mean grid?)"),
    (BASE + 'summary: {group_by: nothing}', "group_by 'nothing' is neither"),
    ('scenarios: [boat]\nseeds: [1]\n', "unknown scenario 'boat' (known: static, turntable, vehicle)"),
    ('scenarios: [static]\nseeds: [-1]\n', "parameter 'seed' = -1"),
    ('scenarios: [static]\nseeds: [1, 1]\n', 'seed 1 is listed twice'),
    ('scenarios: [static]\n', "missing key 'seeds'"),
    ('scenarios: [static\n', 'is not valid YAML'),
    (None, 'cannot read campaign SPEC'),
])
def test_spec_errors_are_one_line_and_nothing_runs(tmp_path, capsys, text, needle):
    spec = tmp_path / 'missing.yaml' if text is None else _spec(tmp_path, text)
    out = tmp_path / 'out'
    assert main(['campaign', str(spec), '--out', str(out), '--serial', '--no-progress']) == 2
    lines = _err_lines(capsys)
    assert len(lines) == 1, lines
    assert lines[0].startswith('limu-damping campaign: error: ') and 'SPEC' in lines[0]
    assert needle in lines[0]
    assert not out.exists()                    # refused before any run (or folder) exists


def test_unreachable_scheduler_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(campaign_executor, 'CONNECT_TIMEOUT_S', 1.0)
    with socket.socket() as s:                 # a port nobody listens on
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    spec = _spec(tmp_path, TINY.replace('SEEDS', '[1]'))
    out = tmp_path / 'out'
    address = f'tcp://127.0.0.1:{port}'
    assert main(['campaign', str(spec), '--out', str(out), '--scheduler', address,
                 '--no-progress']) == 1
    lines = _err_lines(capsys)
    assert len(lines) == 1, lines
    assert lines[0].startswith(f'limu-damping campaign: error: cannot reach the Dask scheduler at '
                               f'{address}')
    assert not (out / 'runs.jsonl').exists()


# ----------------------------------------------------------------------------- plan

def test_run_keys_follow_the_resolved_parameters():
    base = {'scenarios': [{'scenario': 'static', 'set': {'simulator.duration_s': 4.0}}],
            'seeds': [1, 2]}
    plain = plan_from_doc(base)
    # an explicit default (int for a float parameter) resolves to the same run
    same = plan_from_doc({**base, 'set': {'primary.K_omega': 1}})
    assert [r.key for r in plain.runs] == [r.key for r in same.runs]
    assert same.runs[0].columns == {'simulator.scenario': 'static', 'simulator.duration_s': 4.0,
                                    'primary.K_omega': 1.0}
    assert len({r.key for r in plain.runs}) == 2          # the seed is part of the key
    other = plan_from_doc({**base, 'set': {'primary.K_omega': 0.5}})
    assert not {r.key for r in other.runs} & {r.key for r in plain.runs}
    # two grid blocks sharing their baseline (full mode, 1 s filter period: the defaults)
    blocks = plan_from_doc({**base, 'grid': [
        {'mode': {'full': {'secondary.damping_mode': 'full'},
                  'partial': {'secondary.damping_mode': 'partial'}}},
        {'secondary.filter_period_s': [1.0, 2.0]}]})
    assert len(blocks.runs) == 8 and len(blocks.unique_runs()) == 6
    assert blocks.group_by == 'mode'
    assert blocks.cell_columns == ('scenario', 'secondary.filter_period_s')
    assert blocks.label_columns == ('scenario', 'mode')
    shared = [r for r in blocks.runs if r.seed == 1 and r.labels.get('mode') in ('full', None)
              and r.columns['secondary.filter_period_s'] == 1.0]
    assert len(shared) == 2 and shared[0].key == shared[1].key


def test_flatten_metrics_names_follow_the_json():
    flat = flatten_metrics({'bag': '/tmp/x', 'secondary.anees': np.float64(15.2),
                            'secondary.attitude_rms_deg': [0.1, 0.2, 0.3],
                            'primary.drift_error_deg_per_h': {'60s': [1.0, 2.0, 3.0]},
                            'faults.events': [{'kind': 'x'}], 'secondary.outputs': 451,
                            'not_available': {'secondary.max_outage_drift_m': 'no GPS outage'}})
    assert flat == {'secondary.anees': 15.2, 'secondary.attitude_rms_deg[0]': 0.1,
                    'secondary.attitude_rms_deg[1]': 0.2, 'secondary.attitude_rms_deg[2]': 0.3,
                    'primary.drift_error_deg_per_h[60s][0]': 1.0,
                    'primary.drift_error_deg_per_h[60s][1]': 2.0,
                    'primary.drift_error_deg_per_h[60s][2]': 3.0, 'secondary.outputs': 451}
    assert type(flat['secondary.anees']) is float


def test_ledger_drops_a_torn_last_line(tmp_path):
    ledger = Ledger(tmp_path / 'runs.jsonl')
    ledger.append({'key': 'a', 'status': 'ok'})
    with open(ledger.path, 'ab') as f:
        f.write(b'{"key": "b", "sta')                       # killed mid-write
    assert set(ledger.load()) == {'a'}
    ledger.append({'key': 'c', 'status': 'ok'})
    assert set(ledger.load()) == {'a', 'c'}
    assert ledger.path.read_text().count('\n') == 2


# ----------------------------------------------------------------------------- runs (serial)

def test_resume_does_not_redo_finished_runs(tmp_path, capsys, executed):
    out = tmp_path / 'out'
    rclpy_before = 'rclpy' in sys.modules
    spec = _spec(tmp_path, TINY.replace('SEEDS', '[1, 2]'))
    args = ['campaign', str(spec), '--out', str(out), '--serial', '--no-progress']
    assert main(args) == 0
    assert len(executed) == 2
    first = _table(out)
    assert first.num_rows == 2 and first.column('status').to_pylist() == ['ok', 'ok']
    assert all(np.isfinite(v) for v in first.column('primary.angular_error_reduction').to_pylist())
    if not rclpy_before:
        assert 'rclpy' not in sys.modules      # a campaign never starts ROS
    # the same SPEC again: nothing runs, the table is unchanged
    assert main(args) == 0
    assert len(executed) == 2 and _identical(_table(out), first)
    assert '2 finished earlier, 0 to run' in capsys.readouterr().err
    # one more seed: only its run
    _spec(tmp_path, TINY.replace('SEEDS', '[1, 2, 3]'))
    assert main(args) == 0
    assert len(executed) == 3
    table = _table(out)
    assert table.column('seed').to_pylist() == [1, 2, 3]
    assert _identical(table.slice(0, 2), first)
    assert (out / 'runs.jsonl').read_text().count('\n') == 3


def test_failing_run_is_recorded_and_the_others_finish(tmp_path, capsys, executed):
    out = tmp_path / 'out'
    spec = _spec(tmp_path, TINY.replace('SEEDS', '[1, 2]')
                 + 'grid: {primary.input_topic: [/limu/imu/raw, /no/such/topic]}\n')
    args = ['campaign', str(spec), '--out', str(out), '--serial', '--no-progress']
    assert main(args) == 3                              # some runs failed
    err = capsys.readouterr().err
    assert '2 of 4 runs failed' in err
    rows = _table(out).to_pylist()
    assert [r['primary.input_topic'] for r in rows] == ['/limu/imu/raw'] * 2 + ['/no/such/topic'] * 2
    assert [r['status'] for r in rows] == ['ok', 'ok', 'failed', 'failed']
    for r in rows[2:]:
        assert r['error'].startswith('InputTopicError: bag ') and "no topic '/no/such/topic'" in r['error']
        assert RUN_FOLDER in r['error'] and str(tmp_path) not in r['error']
        assert r['primary.angular_error_reduction'] is None
    assert all(r['error'] is None and np.isfinite(r['primary.angular_error_reduction'])
               for r in rows[:2])
    summary = (out / 'summary.md').read_text()
    assert '## Failed runs' in summary and 'primary.input_topic=/no/such/topic seed=2' in summary
    # failures are results: not redone on resume unless asked
    assert main(args) == 3 and len(executed) == 4
    assert main(args + ['--retry-failed']) == 3 and len(executed) == 6


# ----------------------------------------------------------------------------- Dask

def _short_smoke(tmp_path):
    """The smoke SPEC with its drive halved to 30 s (12 s at rest, a 10 s alignment, a 5 s GPS outage
    from t = 20 s): the same grid, seeds and metrics; the table's independence of the number of
    workers does not need a long drive, and the runs are most of this test's time."""
    import yaml
    doc = yaml.safe_load(SMOKE.read_text())
    (scenario,) = doc['scenarios']
    scenario['set'].update({'simulator.duration_s': 30.0,
                            'simulator.vehicle_initial_stationary_s': 12.0,
                            'simulator.gps_outage_windows_s': [20.0, 5.0],
                            'secondary.alignment_duration_s': 10.0})
    return _spec(tmp_path, yaml.safe_dump(doc, sort_keys=False), 'smoke.yaml')


@pytest.mark.slow
def test_smoke_campaign_same_table_on_1_and_2_workers(tmp_path, capsys):
    smoke = _short_smoke(tmp_path)
    tables = {}
    for n in (1, 2):
        out = tmp_path / f'w{n}'
        assert main(['campaign', str(smoke), '--out', str(out), '--workers', str(n),
                     '--no-progress']) == 0
        tables[n] = out
    a, b = _table(tables[1]), _table(tables[2])
    assert _identical(a, b)
    assert (tables[1] / 'results.csv').read_bytes() == (tables[2] / 'results.csv').read_bytes()
    rows = a.to_pylist()
    assert [(r['secondary.damping_mode'], r['seed']) for r in rows] == [
        ('full', 1), ('full', 2), ('partial', 1), ('partial', 2)]
    assert all(r['status'] == 'ok' for r in rows)
    for r in rows:                       # GPS sigma 2.5 m per axis: a working filter is within it
        assert 0.2 < r['secondary.horizontal_rms_m'] < 5.0
        assert np.isfinite(r['secondary.anees']) and np.isfinite(r['secondary.attitude_rms_deg[2]'])
    # every metric evaluate names is a column (scalar names unchanged)
    assert {'secondary.max_outage_drift_m', 'primary.angular_error_reduction'} <= set(a.column_names)
    for n in (1, 2):
        assert (tables[n] / 'summary.md').is_file() and (tables[n] / 'summary.html').is_file()
        assert (tables[n] / 'plots' / 'cell_000.png').stat().st_size > 0
    capsys.readouterr()
    # resume through the Dask path: nothing left, no cluster started
    assert main(['campaign', str(smoke), '--out', str(tables[2]), '--no-progress']) == 0
    assert '4 finished earlier, 0 to run' in capsys.readouterr().err


def _interrupt_mid_run(spec, out, n_runs, how):
    """Start a 1-worker campaign and stop it once two runs are in the ledger; None if it had
    already run (nearly) every run by then, as a starved test process may see: the caller tries
    again.

    ``how``: ``'ctrl-c'`` is SIGINT twice to the whole process group (a terminal's Ctrl-C) with the
    campaign started as a script's background job, which inherits SIGINT ignored; ``'sigterm'``
    is SIGTERM to the campaign's own process (a batch system's stop)."""
    ledger = out / 'runs.jsonl'
    cmd = [sys.executable, '-m', 'limu_damping.cli.main', 'campaign', str(spec), '--out', str(out),
           '--workers', '1', '--no-progress']
    if how == 'ctrl-c':
        cmd = ['sh', '-c', 'trap "" INT; exec "$@"', 'sh'] + cmd
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ))
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if ledger.exists() and ledger.read_text().count('\n') >= 2:
            break
        time.sleep(0.1)
    assert proc.poll() is None, proc.communicate()
    if ledger.read_text().count('\n') >= n_runs - 1:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return None
    if how == 'ctrl-c':
        os.killpg(proc.pid, signal.SIGINT)
        time.sleep(0.05)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGINT)          # a double Ctrl-C: the table is still whole
    else:
        proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


@pytest.mark.slow
@pytest.mark.parametrize('how', ['ctrl-c', 'sigterm'])
def test_interrupt_leaves_a_consistent_partial_table(tmp_path, executed, how):
    """A campaign stopped mid-run (Ctrl-C at a terminal, or SIGTERM) writes exactly the finished
    runs and resumes from them."""
    n_runs = 12
    # 60 s of data per run (about 1 s of CPU): the campaign outlasts any pause of this test process
    spec = _spec(tmp_path, TINY.replace('SEEDS', f'{{first: 1, count: {n_runs}}}')
                 .replace('duration_s: 4.0', 'duration_s: 60.0'))
    for attempt in range(3):
        out = tmp_path / f'out{attempt}'
        interrupted = _interrupt_mid_run(spec, out, n_runs, how)
        if interrupted is not None:
            break
    assert interrupted is not None, 'every attempt finished all runs before it could be stopped'
    returncode, err = interrupted
    ledger = out / 'runs.jsonl'
    assert returncode == 130, err
    assert 'interrupted' in err and 'Traceback' not in err
    finished = Ledger(ledger).load()
    assert 2 <= len(finished) < n_runs
    table = _table(out)
    plan_keys = [r['key'] for r in json.loads((out / 'plan.json').read_text())['runs']]
    keys = table.column('key').to_pylist()
    assert sorted(keys) == sorted(finished)                           # every finished row, no other
    assert keys == [k for k in plan_keys if k in keys]                # in plan order
    assert set(table.column('status').to_pylist()) == {'ok'}
    assert (out / 'results.csv').read_text().count('\n') == table.num_rows + 1
    assert not [p.name for p in out.iterdir() if p.name.endswith('.tmp')]
    # resume: only the rest runs; the rows already there stay as they were
    assert main(['campaign', str(spec), '--out', str(out), '--serial', '--no-progress']) == 0
    assert len(executed) == n_runs - len(finished)
    full = _table(out)
    assert full.num_rows == n_runs
    done = {r['key']: json.dumps(r) for r in table.to_pylist()}
    for row in full.to_pylist():       # a metric that later runs add is a new column, None here
        if row['key'] in done:
            before = json.loads(done[row['key']])
            assert json.dumps({k: row[k] for k in before}) == done[row['key']]
            assert all(row[k] is None for k in row.keys() - before.keys())


REGIMES = """
name: regimes_example
scenarios:
  - name: drive_500s
    scenario: vehicle
    set: {simulator.duration_s: 500.0}
seeds: {first: 101, count: 10}
grid:
  - grade:
      rlg: {}
      fog: &fog
        simulator.gyro_turn_on_drift_deg_per_h: [1.0, 1.0]
        simulator.gyro_arw_deg_per_sqrt_h: 0.05
        secondary.gyro_arw_deg_per_sqrt_h: 0.05
        secondary.initial_sigma_gyro_drift_deg_per_h: 1.0
      mems:
        simulator.gyro_turn_on_drift_deg_per_h: [10.0, 10.0]
        simulator.gyro_arw_deg_per_sqrt_h: 0.2
        simulator.accel_bias_ug: 2000.0
        secondary.gyro_arw_deg_per_sqrt_h: 0.2
        secondary.initial_sigma_gyro_drift_deg_per_h: 10.0
        secondary.initial_sigma_accel_bias_ug: 2000.0
    mode: &modes
      open_loop: {secondary.damping_mode: open_loop}
      full: {secondary.damping_mode: full}
      partial_0.5: {secondary.damping_mode: partial, secondary.damping_lambda_pos: 0.5,
                    secondary.damping_lambda_vel: 0.5, secondary.damping_lambda_att: 0.5}
      partial_0.9: {secondary.damping_mode: partial, secondary.damping_lambda_pos: 0.9,
                    secondary.damping_lambda_vel: 0.9, secondary.damping_lambda_att: 0.9}
      partial_0.99: {secondary.damping_mode: partial, secondary.damping_lambda_pos: 0.99,
                     secondary.damping_lambda_vel: 0.99, secondary.damping_lambda_att: 0.99}
      adaptive: {secondary.damping_mode: adaptive}
  - gps:
      1hz: {simulator.gps_outage_windows_s: [0.0, 0.0]}
      fix_10s: {simulator.gps_rate_hz: 0.1, simulator.gps_outage_windows_s: [0.0, 0.0]}
      outage_60s: {simulator.gps_outage_windows_s: [300.0, 60.0]}
      outage_300s: {simulator.gps_outage_windows_s: [150.0, 300.0]}
    mode: *modes
  - heading:
      err_1deg: {secondary.alignment: parameters, secondary.initial_heading_deg: 1.0,
                 secondary.initial_sigma_heading_deg: 1.0}
      err_20deg: {secondary.alignment: parameters, secondary.initial_heading_deg: 20.0,
                  secondary.initial_sigma_heading_deg: 20.0}
    mode: *modes
  - outliers:
      none: {simulator.gps_outlier_probability: 0.0}
      3pct_30m: {simulator.gps_outlier_probability: 0.03, simulator.gps_outlier_magnitude_m: 30.0}
      10pct_100m: {simulator.gps_outlier_probability: 0.1, simulator.gps_outlier_magnitude_m: 100.0}
    mode: *modes
"""


def test_the_regime_study_grids_are_expressible():
    """Sensor grades, GPS aiding and outages, heading error, outliers, the damping modes with
    partial Lambda values, 10 seeds per cell: one SPEC (one factor at a time against the modes)."""
    import yaml
    plan = plan_from_doc(yaml.safe_load(REGIMES))
    assert len(plan.runs) == (3 + 4 + 2 + 3) * 6 * 10
    assert plan.group_by == 'mode'
    assert plan.cell_columns == ('scenario', 'grade', 'gps', 'heading', 'outliers')
    cells = {}
    for r in plan.runs:
        cells.setdefault(tuple(r.labels.get(c) for c in plan.cell_columns) + (r.labels['mode'],),
                         set()).add(r.seed)
    assert len(cells) == 12 * 6 and all(len(seeds) == 10 for seeds in cells.values())
    mems = next(r for r in plan.runs if r.labels.get('grade') == 'mems'
                and r.labels['mode'] == 'partial_0.99')
    assert mems.simulator['accel_bias_ug'] == 2000.0
    assert mems.simulator['gyro_turn_on_drift_deg_per_h'] == [10.0, 10.0]
    assert mems.process_overrides['secondary.damping_lambda_att'] == 0.99
    assert mems.columns['secondary.damping_mode'] == 'partial'
    fix_10s = next(r for r in plan.runs if r.labels.get('gps') == 'fix_10s')
    assert fix_10s.simulator['gps_rate_hz'] == 0.1 and fix_10s.simulator['gps_outage_windows_s'] \
        == [0.0, 0.0]
    # the unfactored settings of each block are the shipped defaults
    assert fix_10s.columns['simulator.gps_outlier_probability'] == 0.03


def test_a_grade_names_a_sensor_profile_for_the_simulator_and_both_levels():
    """docs/campaigns.md's sensor grades: ``simulator.sensor_profile`` gives the simulator the
    profile's rate and errors; the levels' ``sensor_profile`` reaches process as its overrides."""
    grade = {'simulator.sensor_profile': 'industrial_mems', 'primary.sensor_profile': 'industrial_mems',
             'secondary.sensor_profile': 'industrial_mems'}
    plan = plan_from_doc({'scenarios': ['vehicle'], 'seeds': [1],
                          'grid': {'grade': {'rlg': {}, 'mems': grade}}})
    rlg, mems = (next(r for r in plan.runs if r.labels['grade'] == g) for g in ('rlg', 'mems'))
    assert rlg.simulator['imu_rate_hz'] == 1000 and mems.simulator['imu_rate_hz'] == 200
    assert mems.simulator['gyro_turn_on_drift_deg_per_h'] != rlg.simulator['gyro_turn_on_drift_deg_per_h']
    assert mems.process_overrides == {'primary.sensor_profile': 'industrial_mems',
                                      'secondary.sensor_profile': 'industrial_mems'}
    assert rlg.key != mems.key
