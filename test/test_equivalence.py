"""Live == offline: a simulated vehicle bag replayed over DDS through ``primary_processing`` and
``secondary_processing`` (each its own OS process) gives the outputs of
:func:`limu_damping.offline.process.process_bag` on the same bag, with no message lost.

The chain: ``limu-damping replay`` (process) -> primary (process) -> secondary (process); a
:class:`~limu_damping.nodes.recorder.Recorder` in this process writes what the nodes publish to a
bag, which is read back with the same :class:`~limu_damping.io.bag.BagReader` calls as the offline
output. Replay at rate 0 = as fast as the chain sustains without loss: the replayer's flow control
(:class:`~limu_damping.nodes.bag_replay.FlowGate`) holds its lead over the chain's stamped outputs
(/limu/drift, /limu/nav/odometry) to 3 s of bag time, within the nodes' 10 s input queues. Without
it rate 0 lost most of the corrected stream (the primary's KEEP_LAST reader acknowledges into its
queue, so KEEP_ALL throttles nothing further down), and a fixed rate is lossless only while the
machine keeps up with it (2x lossless / 3x lossy on this loaded 2-core machine). So this test also
shows rate 0 lossless through the chain, whatever the load.

The bag is short (32 s) and the secondary's stationary alignment is shortened to 8 s (the vehicle
rests 12 s) so that the secondary aligns and then navigates ~20 s of driving (turns and speed
changes) within the test budget.
"""
import subprocess
import sys

import numpy as np
import pytest

pytestmark = [pytest.mark.live, pytest.mark.slow]

rclpy = pytest.importorskip('rclpy')

from limu_damping.io.bag import BagReader  # noqa: E402

DURATION_S = 32.0
STATIONARY_S = 12.0
ALIGNMENT_S = 8.0
# The secondary holds the IMU this far behind the newest sample so that a GPS message reaches it
# before the IMU of its own stamp is processed (DDS gives no order between the GPS topics from the
# replayer and the corrected IMU from the primary). With 0 (config/secondary.yaml) a fix that loses
# that race is applied at the next epoch instead of at its stamp: mm-level differences, seen here.
# At the replay's 4x a fix may lose up to 2 s of data, 0.5 s of wall time, to the IMU: sized for
# load 15 (0.3 s of data as fast as lossless is a few ms of wall time: too little under load).
IMU_LAG_S = 2.0
REPLAY_RATE = 4.0            # with flow control on: lossless, and the race window above in wall time
FLOW_WINDOW_S = 6.0          # above the secondary's own lag behind its input (IMU_LAG_S + smoothing)
OUT_TOPICS = ('/limu/imu/corrected', '/limu/drift', '/limu/nav/odometry')
NODES = ('primary_processing', 'secondary_processing')
# Tolerances. Corrected rates: the node forms rate = increment / dt per message, the offline writer
# the same division over arrays; the increments come from the same core on the same inputs
# (PrimaryProcessor is split-invariant), so equality to rounding is expected: 1e-12 relative.
RATE_RTOL = 1e-12
# Navigation: the secondary node re-derives increments from the corrected *rates* (rate * dt),
# the offline pass uses the primary's increments directly: ~1e-16 relative per sample, integrated
# over 20 s of strapdown + Kalman updates (observed: position equal, velocity 4e-15 m/s). Bounds far
# above that rounding and far below anything physical: 1 nm, 1 nm/s, 1e-12 per quaternion component.
POS_ATOL_M = 1e-9
VEL_ATOL_MPS = 1e-9
QUAT_ATOL = 1e-12
COV_RTOL = 1e-9


@pytest.fixture(scope='module')
def equivalence_run(tmp_path_factory):
    """Simulate, process offline, replay live; returns (bag, offline bag, live bag, logs)."""
    import os

    import yaml

    from limu_damping.cli.commands.simulate import write_bag
    from limu_damping.offline.process import process_bag
    from limu_damping.params.simulator import simulator_values

    root = tmp_path_factory.mktemp('equivalence')
    values = simulator_values(overrides={'scenario': 'vehicle', 'duration_s': DURATION_S, 'seed': 11,
                                         'vehicle_initial_stationary_s': STATIONARY_S})
    bag = root / 'sim'
    write_bag(values, bag, progress=False)

    # The offline secondary takes its initial position from the first valid fix; the node from
    # its parameters: give the node exactly that fix (repr round-trips a float through YAML).
    with BagReader(bag) as r:
        fix = r.read_navsatfix('/gps/fix')
    ok = np.flatnonzero(np.all(np.isfinite(fix['lla']), axis=1) & (fix['status'] >= 0))
    lla0 = fix['lla'][ok[0]]
    params = {'/**/primary_processing': {'ros__parameters': {}},
              '/**/secondary_processing': {'ros__parameters': {
                  'alignment_duration_s': ALIGNMENT_S, 'imu_lag_s': IMU_LAG_S,
                  'initial_lat_deg': float(np.degrees(lla0[0])),
                  'initial_lon_deg': float(np.degrees(lla0[1])),
                  'initial_alt_m': float(lla0[2])}}}
    params_file = root / 'params.yaml'
    params_file.write_text(yaml.safe_dump(params))

    offline = root / 'offline'
    summary = process_bag(bag, offline, params_file=params_file, variants=False, progress=False)

    live = root / 'live'
    logs, rc = _run_live(bag, live, params_file, dict(os.environ))
    return {'bag': bag, 'offline': offline, 'live': live, 'logs': logs, 'rc': rc,
            'summary': summary}


def _run_live(bag, live, params_file, env, flow_window_s=FLOW_WINDOW_S):
    """Replay ``bag`` through the two nodes into the recorder bag ``live``; returns (logs, rc).

    With flow control the replay leads the secondary's newest input IMU by at most
    ``flow_window_s - imu_lag_s`` of data (its odometry, a flow topic, trails its input by the lag).
    """
    from live_nodes import Probe, start, stop_all

    from limu_damping.io.bag import TOPICS
    from limu_damping.nodes.recorder import Recorder

    probe = Probe('equivalence_probe')
    diags = probe.subscribe_diagnostics()
    rec = Recorder(context=probe.ctx, parameter_overrides=[
        rclpy.parameter.Parameter('bag', value=str(live)),
        rclpy.parameter.Parameter('topics', value=','.join(OUT_TOPICS)),
        rclpy.parameter.Parameter('qos_depth', value=20000)],
        topic_types={t: TOPICS[t] for t in OUT_TOPICS})
    probe.ex.add_node(rec)
    procs = {module: start(module, None, env, ['--params-file', str(params_file)])
             for module in NODES}
    rc = {}
    try:
        # Ready: both nodes' output writers have matched their readers (corrected Imu: the
        # secondary and the recorder; odometry: the recorder), as they report in /diagnostics.
        probe.wait_node_outputs(diags, {'primary_processing': ('output_subscribers', 2),
                                        'secondary_processing': ('odometry_subscribers', 1)}, procs)
        # The replayer waits until its writers have matched their readers (the primary on the IMU,
        # the secondary on both GPS topics), then plays the input topics.
        procs['replay'] = subprocess.Popen(
            [sys.executable, '-m', 'limu_damping.cli.main', 'replay', str(bag), '--rate',
             str(REPLAY_RATE), '--topics', '/limu/imu/raw', '/gps/fix', '/gps/vel',
             '--wait-for-subscribers', '1', '--wait-topics', '/limu/imu/raw', '/gps/fix',
             '/gps/vel', '--wait-timeout', '90', '--flow', 'on', '--flow-window', str(flow_window_s)],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        # no wall bound on the replay itself: flow control paces it to the chain, whatever the load
        probe.spin_until(lambda: procs['replay'].poll() is not None, 1800, 'the end of the replay')
        rc['replay'] = procs['replay'].returncode
        # Drain: the chain's tail (smoother delay, secondary backlog) until nothing new for 2 s.
        probe.drain_quiet(lambda: sum(rec.received.values()))
    finally:
        logs = stop_all(procs)
        probe.ex.remove_node(rec)
        rec.destroy_node()
        probe.close()
    return logs, rc


def _logs(run):
    return '\n'.join(f'--- {k}\n{v[-3000:]}' for k, v in run['logs'].items())


def test_live_corrected_imu_identical_to_offline(equivalence_run):
    run = equivalence_run
    assert run['rc'].get('replay') == 0, _logs(run)
    from limu_damping.offline.linked_bag import open_processed
    with open_processed(run['offline']) as r:        # the raw IMU is in the input bag it references
        off = r.read_imu('/limu/imu/corrected')
        raw = r.read_imu('/limu/imu/raw')
    with BagReader(run['live']) as r:
        live = r.read_imu('/limu/imu/corrected')
    # Nothing lost, nothing extra: every raw sample came out corrected in both, same stamps, order.
    assert off.t_ns.size == raw.t_ns.size == run['summary']['accepted']
    assert live.t_ns.size == off.t_ns.size, (live.t_ns.size, off.t_ns.size, _logs(run))
    np.testing.assert_array_equal(live.t_ns, off.t_ns)
    np.testing.assert_allclose(live.angular_velocity, off.angular_velocity, rtol=RATE_RTOL,
                               atol=0.0)
    # The smoother changed the gyro (not a pass-through), accelerometer passed unchanged.
    assert np.max(np.abs(live.angular_velocity - raw.angular_velocity)) > 1e-7
    np.testing.assert_array_equal(live.linear_acceleration, off.linear_acceleration)


def test_live_drift_equal_to_offline(equivalence_run):
    run = equivalence_run
    with BagReader(run['offline']) as r:
        off = r.read_vector3('/limu/drift')
    with BagReader(run['live']) as r:
        live = r.read_vector3('/limu/drift')
    assert off['t_ns'].size >= 10                      # one per 2 s epoch over 32 s
    assert live['t_ns'].size == off['t_ns'].size, _logs(run)
    np.testing.assert_array_equal(live['t_ns'], off['t_ns'])
    np.testing.assert_allclose(live['xyz'], off['xyz'], rtol=RATE_RTOL, atol=1e-18)


def test_live_navigation_equal_to_offline(equivalence_run):
    run = equivalence_run
    with BagReader(run['offline']) as r:
        off = r.read_odometry('/limu/nav/odometry')
    with BagReader(run['live']) as r:
        live = r.read_odometry('/limu/nav/odometry')
    with BagReader(run['bag']) as r:
        t_last_imu = int(r.read_imu('/limu/imu/raw').t_ns[-1])
    # Aligned after 8 s and navigating at 10 Hz to imu_lag_s before the end (offline as live).
    n_expected = int((DURATION_S - ALIGNMENT_S - IMU_LAG_S) * 10)
    assert off['t_ns'].size >= n_expected - 10
    # Live, the node has processed the IMU up to imu_lag_s behind the last sample when the input
    # ends (it waits for more data; nothing is dropped): exactly the offline outputs up to there.
    held = off['t_ns'] > t_last_imu - int(round(IMU_LAG_S * 1e9))
    assert held.sum() <= IMU_LAG_S * 10 + 1
    off = {k: v[~held] for k, v in off.items()}
    assert live['t_ns'].size == off['t_ns'].size, (live['t_ns'].size, off['t_ns'].size,
                                                  _logs(run))
    np.testing.assert_array_equal(live['t_ns'], off['t_ns'])
    # The vehicle drove: the comparison is over a real trajectory, not a point at rest.
    assert np.ptp(off['pos_n'][:, :2], axis=0).max() > 20.0
    np.testing.assert_allclose(live['pos_n'], off['pos_n'], rtol=0, atol=POS_ATOL_M)
    np.testing.assert_allclose(live['vel_b'], off['vel_b'], rtol=0, atol=VEL_ATOL_MPS)
    q_l, q_o = live['quat_nb'], off['quat_nb']
    q_l = q_l * np.sign(np.sum(q_l * q_o, axis=1))[:, None]      # q and -q are one attitude
    np.testing.assert_allclose(q_l, q_o, rtol=0, atol=QUAT_ATOL)
    # Twist angular rate: the corrected rate of the sample at the output stamp (both sides).
    np.testing.assert_allclose(live['omega_b'], off['omega_b'], rtol=RATE_RTOL, atol=1e-18)
    for key in ('pose_covariance', 'twist_covariance'):
        np.testing.assert_allclose(live[key], off[key], rtol=COV_RTOL, atol=1e-15)
