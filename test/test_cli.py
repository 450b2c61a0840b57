"""`limu-damping simulate`: bag content, refusal to overwrite, one-line errors, exit codes."""
import subprocess
import sys

import numpy as np
import pytest

from limu_damping.cli.main import main
from limu_damping.io.bag import SIMULATOR_TOPICS, TOPICS, BagReader


def _err_lines(capsys):
    return [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]


def test_simulate_writes_the_node_topics(tmp_path, capsys):
    out = tmp_path / 'bag'
    assert main(['simulate', '--scenario', 'static', '--duration', '3', '--seed', '4',
                 '--out', str(out), '--no-progress']) == 0
    with BagReader(out) as br:
        topics = br.topics
        assert set(topics) == set(SIMULATOR_TOPICS)
        assert all(topics[t].msgtype == TOPICS[t] for t in topics)
        imu = br.read_imu()
        # Sample k covers (t_{k-1}, t_k] and is stamped t_k = k * 1 ms; bag time = stamp.
        assert np.array_equal(imu.t_ns, np.arange(1, 3001) * 1_000_000)
        assert topics['/limu/truth/drift'].count == 30              # 10 Hz
        assert topics['/clock'].count == 300                         # every publish_batch = 10
        # REP-145 covariances from the configured noise, the same on every message.
        assert np.all(imu.angular_velocity_covariance[:, 0] > 0)
        assert np.all(imu.orientation_covariance[:, 0] == -1)
        # A static level IMU measures about +g on body z (FLU).
        assert abs(imu.linear_acceleration[:, 2].mean() - 9.815) < 0.01
        params = br.custom_data['limu_damping.simulator_params']
        assert '"seed": 4' in params


def test_simulate_is_deterministic(tmp_path):
    for name in ('a', 'b'):
        assert main(['simulate', '--duration', '1', '--seed', '9', '--out',
                     str(tmp_path / name), '--no-progress']) == 0
    with BagReader(tmp_path / 'a') as a, BagReader(tmp_path / 'b') as b:
        assert np.array_equal(a.read_imu().angular_velocity, b.read_imu().angular_velocity)


def test_simulate_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / 'bag'
    assert main(['simulate', '--duration', '1', '--out', str(out), '--no-progress']) == 0
    before = sorted(p.name for p in out.iterdir())
    mtime = (out / 'metadata.yaml').stat().st_mtime_ns
    capsys.readouterr()
    assert main(['simulate', '--duration', '1', '--out', str(out), '--no-progress']) == 2
    lines = _err_lines(capsys)
    assert len(lines) == 1 and 'exists' in lines[0] and '--overwrite' in lines[0]
    assert sorted(p.name for p in out.iterdir()) == before
    assert (out / 'metadata.yaml').stat().st_mtime_ns == mtime
    assert main(['simulate', '--duration', '2', '--out', str(out), '--overwrite',
                 '--no-progress']) == 0
    with BagReader(out) as br:
        assert br.topics['/limu/imu/raw'].count == 2000


@pytest.mark.parametrize('extra, needle', [
    (['--duration', '-5'], "'duration_s'"),
    (['--duration', '0'], "'duration_s'"),
    (['--params', 'PARAMS_UNKNOWN'], "'gyro_arw_typo'"),
    (['--params', 'PARAMS_BADTYPE'], "'seed'"),
    (['--params', 'PARAMS_MISSING'], 'does not exist'),
    (['--params', 'PARAMS_MALFORMED'], 'PARAMS_MALFORMED.yaml: is not valid YAML (line 3'),
    (['--params', 'PARAMS_SECTION_TYPO'], "'rlg_simulatr' applies to no node of limu_damping "
                                          "(did you mean 'rlg_simulator'?)"),
])
def test_simulate_errors_are_one_line(tmp_path, capsys, extra, needle):
    files = {
        'PARAMS_UNKNOWN': 'rlg_simulator:\n  ros__parameters:\n    gyro_arw_typo: 1.0\n',
        'PARAMS_BADTYPE': 'rlg_simulator:\n  ros__parameters:\n    seed: "one"\n',
        'PARAMS_MALFORMED': 'rlg_simulator:\n  ros__parameters:\n    seed: [1\n',
        'PARAMS_SECTION_TYPO': 'rlg_simulatr:\n  ros__parameters:\n    seed: 2\n',
    }
    extra = list(extra)
    for i, a in enumerate(extra):
        if a.startswith('PARAMS_'):
            path = tmp_path / f'{a}.yaml'
            if a in files:
                path.write_text(files[a])
            extra[i] = str(path)
    out = tmp_path / 'bag'
    assert main(['simulate', '--out', str(out), '--no-progress'] + extra) == 2    # usage error
    lines = _err_lines(capsys)
    assert len(lines) == 1, lines
    assert lines[0].startswith('limu-damping simulate: error:') and needle in lines[0]
    assert not out.exists()                 # nothing half-written


def test_params_file_is_applied(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('rlg_simulator:\n  ros__parameters:\n    imu_rate_hz: 500\n'
                    '    truth_rate_hz: 5.0\n    qos_depth: 200\n')     # node-only name ignored
    out = tmp_path / 'bag'
    assert main(['simulate', '--duration', '2', '--params', str(path), '--out', str(out),
                 '--no-progress']) == 0
    with BagReader(out) as br:
        assert br.topics['/limu/imu/raw'].count == 1000
        assert br.topics['/limu/truth/angle'].count == 10


@pytest.mark.slow
def test_console_script_exit_codes(tmp_path):
    """As a process: argparse errors exit 2, an output refused before the work 2 with one line,
    success 0."""
    cmd = [sys.executable, '-m', 'limu_damping.cli.main', 'simulate']
    r = subprocess.run(cmd + ['--scenario', 'moon', '--out', str(tmp_path / 'x')],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and 'invalid choice' in r.stderr
    (tmp_path / 'x').mkdir()
    (tmp_path / 'x' / 'metadata.yaml').write_text('x')
    r = subprocess.run(cmd + ['--duration', '1', '--out', str(tmp_path / 'x')],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize('argv', [['--help'], ['report', '--help'], []])
def test_only_the_chosen_command_is_imported(argv):
    """The command list imports no command's module (the processors' numba stays out of
    `limu-damping --help`), one command's help only its own, and every command is still listed."""
    code = ('import sys\n'
            'from limu_damping.cli.main import COMMANDS, main\n'
            'try:\n'
            f'    main({argv!r})\n'
            'except SystemExit:\n'
            '    pass\n'
            'loaded = sorted(m.rsplit(".", 1)[1] for m in sys.modules\n'
            '                if m.startswith("limu_damping.cli.commands."))\n'
            'print(",".join(loaded)); print("numba" in sys.modules)\n')
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    loaded, numba_loaded = res.stdout.splitlines()[-2:]
    if not argv or argv == ['--help']:
        assert loaded == '' and numba_loaded == 'False'
        listing = res.stdout + res.stderr
        assert all(name in listing for name in ('simulate', 'process', 'evaluate', 'campaign'))
    else:  # report builds on evaluate's module, nothing else
        assert set(loaded.split(',')) == {argv[0], 'evaluate'}
        assert res.stdout.startswith('usage: limu-damping report')
