"""Two complete pipelines side by side on one DDS domain, in the namespaces /robot1 and /robot2.

Each pipeline is ``limu-damping replay`` -> ``primary_processing`` -> ``secondary_processing``
(three OS processes, all started with ``--ros-args -r __ns:=/robotN`` and nothing else about
names), fed by its own simulated vehicle bag (different seeds and lengths), and recorded by a
:class:`~limu_damping.nodes.recorder.Recorder` in the same namespace inside this process. No
cross-talk means: each pipeline's recorded outputs are those of
:func:`limu_damping.offline.process.process_bag` on its own bag (same stamps, same values to
rounding, as in test_equivalence.py) -- a single sample of the other robot in a primary's input
would change its sample count and its smoothed stream, one fix in a secondary its navigation.
The bag names stay the package's (/limu/imu/raw, /gps/fix): the replayer moves them into its
namespace, the recorder writes them back under those names.
"""
import subprocess
import sys

import numpy as np
import pytest

pytestmark = [pytest.mark.live, pytest.mark.slow]

rclpy = pytest.importorskip('rclpy')

from limu_damping.io.bag import BagReader  # noqa: E402

ROBOTS = {'/robot1': {'seed': 21, 'duration_s': 20.0}, '/robot2': {'seed': 22, 'duration_s': 24.0}}
STATIONARY_S = 10.0
ALIGNMENT_S = 6.0
IMU_LAG_S = 2.0              # as test_equivalence: a fix racing the corrected IMU keeps its stamp
REPLAY_RATE = 4.0            # with flow control: the race window is IMU_LAG_S / 4 of wall time
FLOW_WINDOW_S = 6.0
OUT_TOPICS = ('imu/corrected', 'drift', 'nav/odometry')       # relative: in each recorder's
NODES = ('primary_processing', 'secondary_processing')
RATE_RTOL = 1e-12            # tolerances of test_equivalence.py (the reasons are stated there)
POS_ATOL_M = 1e-9
VEL_ATOL_MPS = 1e-9


def _robot_inputs(root, ns, seed, duration_s):
    """The robot's simulated bag, its parameter file (initial position: the bag's first fix) and
    the offline reference."""
    import yaml

    from limu_damping.cli.commands.simulate import write_bag
    from limu_damping.offline.process import process_bag
    from limu_damping.params.simulator import simulator_values

    name = ns.strip('/')
    bag = root / f'{name}_sim'
    write_bag(simulator_values(overrides={'scenario': 'vehicle', 'duration_s': duration_s,
                                          'seed': seed, 'vehicle_initial_stationary_s': STATIONARY_S}),
              bag, progress=False)
    with BagReader(bag) as r:
        fix = r.read_navsatfix('/gps/fix')
    ok = np.flatnonzero(np.all(np.isfinite(fix['lla']), axis=1) & (fix['status'] >= 0))
    lla0 = fix['lla'][ok[0]]
    params = root / f'{name}_params.yaml'
    # /**/: a section for the node in any namespace (a bare name applies to the root one only)
    params.write_text(yaml.safe_dump({
        '/**/primary_processing': {'ros__parameters': {}},
        '/**/secondary_processing': {'ros__parameters': {
            'alignment_duration_s': ALIGNMENT_S, 'imu_lag_s': IMU_LAG_S,
            'initial_lat_deg': float(np.degrees(lla0[0])),
            'initial_lon_deg': float(np.degrees(lla0[1])), 'initial_alt_m': float(lla0[2])}}}))
    offline = root / f'{name}_offline'
    summary = process_bag(bag, offline, params_file=params, variants=False, progress=False)
    return {'bag': bag, 'params': params, 'offline': offline, 'summary': summary,
            'live': root / f'{name}_live'}


@pytest.fixture(scope='module')
def two_pipelines(tmp_path_factory):
    import os

    root = tmp_path_factory.mktemp('namespaces')
    robots = {ns: _robot_inputs(root, ns, **cfg) for ns, cfg in ROBOTS.items()}
    logs, rc, recorded = _run_live(robots, dict(os.environ))
    return {'robots': robots, 'logs': logs, 'rc': rc, 'recorded': recorded}


def _run_live(robots, env):
    from live_nodes import Probe, start, stop_all

    from limu_damping.nodes.recorder import Recorder

    probe = Probe('namespaces_probe')
    diags = probe.subscribe_diagnostics()
    recs, procs, rc = {}, {}, {}
    try:
        for ns, r in robots.items():
            recs[ns] = Recorder(context=probe.ctx, namespace=ns, parameter_overrides=[
                rclpy.parameter.Parameter('bag', value=str(r['live'])),
                rclpy.parameter.Parameter('topics', value=','.join(OUT_TOPICS)),
                rclpy.parameter.Parameter('qos_depth', value=20000)])
            probe.ex.add_node(recs[ns])
            for module in NODES:
                procs[f'{ns}/{module}'] = start(module, None, env, [
                    '--params-file', str(r['params']), '-r', f'__ns:={ns}'])
        for ns in robots:
            # this namespace's output writers matched their readers (its secondary and recorder)
            probe.wait_node_outputs(diags, {'primary_processing': ('output_subscribers', 2),
                                            'secondary_processing': ('odometry_subscribers', 1)},
                                    procs, hardware_id=ns)
        for ns, r in robots.items():
            procs[f'{ns}/replay'] = subprocess.Popen(
                [sys.executable, '-m', 'limu_damping.cli.main', 'replay', str(r['bag']), '--rate',
                 str(REPLAY_RATE), '--flow', 'on', '--flow-window', str(FLOW_WINDOW_S),
                 '--topics', '/limu/imu/raw', '/gps/fix', '/gps/vel',
                 '--wait-for-subscribers', '1', '--wait-topics', '/limu/imu/raw', '/gps/fix',
                 '/gps/vel', '--wait-timeout', '90', '--ros-args', '-r', f'__ns:={ns}'],
                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        replays = [p for name, p in procs.items() if name.endswith('/replay')]
        # no wall bound on the replays themselves: flow control paces each to its own chain
        probe.spin_until(lambda: all(p.poll() is not None for p in replays), 1800,
                         'the end of both replays')
        rc = {name: p.returncode for name, p in procs.items() if name.endswith('/replay')}
        probe.drain_quiet(lambda: sum(sum(rec.received.values()) for rec in recs.values()))
    finally:
        logs = stop_all(procs)
        recorded = {}
        for ns, rec in recs.items():
            recorded[ns] = (dict(rec.received), dict(rec.bag_names))
            probe.ex.remove_node(rec)
            rec.destroy_node()
        probe.close()
    return logs, rc, recorded


def _logs(run, ns=''):
    return '\n'.join(f'--- {k}\n{v[-6000:]}' for k, v in run['logs'].items() if k.startswith(ns))


def test_names_resolve_in_each_namespace(two_pipelines):
    run = two_pipelines
    assert all(code == 0 for code in run['rc'].values()), (run['rc'], _logs(run))
    for ns in ROBOTS:
        logs = run['logs']
        # start-up lines: the names as resolved, not the parameters
        assert (f'primary processing {ns}/imu/raw -> {ns}/imu/corrected + {ns}/drift'
                in logs[f'{ns}/primary_processing']), _logs(run, ns)
        assert (f'secondary processing {ns}/imu/corrected + {ns}/gps/fix + {ns}/gps/vel -> '
                f'{ns}/nav/odometry' in logs[f'{ns}/secondary_processing']), _logs(run, ns)
        # the bag's names moved into the replayer's namespace
        for recorded, live in (('/limu/imu/raw', 'imu/raw'), ('/gps/fix', 'gps/fix'),
                               ('/gps/vel', 'gps/vel')):
            assert f'{recorded} -> {ns}/{live}' in logs[f'{ns}/replay'], _logs(run, ns)
        # the recorder heard its own namespace and wrote the package's bag names
        received, bag_names = run['recorded'][ns]
        assert bag_names == {f'{ns}/{t}': f'/limu/{t}' for t in OUT_TOPICS}
        with BagReader(run['robots'][ns]['live']) as r:
            assert set(r.topics) == {f'/limu/{t}' for t in OUT_TOPICS}
            assert all(r.topics[f'/limu/{t}'].count == received[f'{ns}/{t}'] for t in OUT_TOPICS)


def test_each_primary_corrects_exactly_its_own_imu(two_pipelines):
    run = two_pipelines
    corrected = {}
    for ns, robot in run['robots'].items():
        with BagReader(robot['bag']) as r:
            n_raw = r.read_imu('/limu/imu/raw').t_ns.size
        with BagReader(robot['offline']) as r:
            off = r.read_imu('/limu/imu/corrected')
            drift_off = r.read_vector3('/limu/drift')
        with BagReader(robot['live']) as r:
            live = r.read_imu('/limu/imu/corrected')
            drift_live = r.read_vector3('/limu/drift')
        # its own samples, every one, and none of the other robot's (whose run is 4 s longer or
        # shorter: an extra sample would show in the count and the stamps)
        assert n_raw == int(ROBOTS[ns]['duration_s'] * 1000)
        assert live.t_ns.size == off.t_ns.size == n_raw, (ns, live.t_ns.size, _logs(run, ns))
        np.testing.assert_array_equal(live.t_ns, off.t_ns)
        np.testing.assert_allclose(live.angular_velocity, off.angular_velocity, rtol=RATE_RTOL,
                                   atol=0.0)
        np.testing.assert_array_equal(drift_live['t_ns'], drift_off['t_ns'])
        np.testing.assert_allclose(drift_live['xyz'], drift_off['xyz'], rtol=RATE_RTOL, atol=1e-18)
        corrected[ns] = live.angular_velocity
    # the two robots' streams differ (different seeds): the equality above is not trivial
    a, b = corrected.values()
    n = min(len(a), len(b))
    assert np.max(np.abs(a[:n] - b[:n])) > 1e-6


def test_each_secondary_navigates_on_its_own_inputs(two_pipelines):
    run = two_pipelines
    for ns, robot in run['robots'].items():
        with BagReader(robot['offline']) as r:
            off = r.read_odometry('/limu/nav/odometry')
        with BagReader(robot['live']) as r:
            live = r.read_odometry('/limu/nav/odometry')
        with BagReader(robot['bag']) as r:
            t_last_imu = int(r.read_imu('/limu/imu/raw').t_ns[-1])
        assert off['t_ns'].size >= int((ROBOTS[ns]['duration_s'] - ALIGNMENT_S - IMU_LAG_S) * 10) - 10
        # the node holds the last imu_lag_s of IMU when its input ends (test_equivalence.py)
        held = off['t_ns'] > t_last_imu - int(round(IMU_LAG_S * 1e9))
        off = {k: v[~held] for k, v in off.items()}
        assert live['t_ns'].size == off['t_ns'].size, (ns, live['t_ns'].size, off['t_ns'].size,
                                                      _logs(run, ns))
        np.testing.assert_array_equal(live['t_ns'], off['t_ns'])
        print(f'--- {ns}: live against offline\n{_logs(run, ns)}')         # shown if this fails
        np.testing.assert_allclose(live['pos_n'], off['pos_n'], rtol=0, atol=POS_ATOL_M)
        np.testing.assert_allclose(live['vel_b'], off['vel_b'], rtol=0, atol=VEL_ATOL_MPS)
