"""``make demo``: the main job end to end in under three minutes: a vehicle drive through the live
pipeline, and the paper's bench test.

1. Simulate a vehicle drive (``limu-damping simulate``: bulk MCAP, much faster than real time): a
   stationary start for the secondary's alignment, turns and speed changes, GPS outliers and one
   GPS outage.
2. LIVE, over real DDS topics, one OS process per node: ``limu-damping replay`` (the ``bag_replay``
   node; by default rate 0 = as fast as the chain sustains without loss, its flow control; ``--rate
   R`` for a fixed factor) -> ``primary_processing`` -> ``secondary_processing``; a
   :class:`~limu_damping.nodes.recorder.Recorder` in this process records what the nodes publish
   (corrected IMU, drift, navigation, sensor errors) and the GPS they consumed. The
   input side (raw IMU, truth) is the replayed bag itself, bit for bit: the evaluation bag is the
   simulated bag plus the recorded outputs, with the parameters the nodes ran with in its metadata
   (what ``evaluate`` reads). Recording the 1 kHz raw stream a second time would cost the recorder
   as much CPU as a node on this 2-core machine and add nothing.
3. ``limu-damping report`` on that bag: metrics, plots, one page. The live nodes do not publish the
   secondary's per-epoch covariance, Λ and innovation records (offline ``process`` writes them),
   so ANEES, the Λ plot and the outlier markers are absent from the live report. (The live outputs
   equal ``limu-damping process`` on the same bag: test/test_equivalence.py.)
4. The paper's bench test, offline: a 900 s static scenario simulated, processed by the same core
   objects (``limu-damping process``, primary level) and reported: angular-error reduction, free-run
   reduction, drift error over the optimal bound, Allan deviation.

    python -m limu_damping.cli.demo --out out/demo [--overwrite] [--quick] [--rate R]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from limu_damping.cli.subprocesses import stop_processes

HEADLINE = ('primary.angular_error_reduction', 'primary.free_run_reduction',
            'primary.drift_error_over_bound', 'primary.allan_quantization_ratio',
            'primary.allan_arw_ratio', 'secondary.horizontal_rms_m', 'secondary.vertical_rms_m',
            'secondary.max_outage_drift_m', 'secondary.anees')
#: What the recorder records live (in its namespace, /limu): the nodes' outputs and the GPS the
#: secondary consumed; the bag names them as the simulated bag does (/limu/..., /gps/...).
LIVE_TOPICS = ('imu/corrected', 'drift', 'nav/odometry', 'nav/fix', 'nav/gyro_bias',
               'nav/accel_bias', 'gps/fix', 'gps/vel', '/diagnostics')
#: Topics the replayer publishes, as the bag names them (the nodes' inputs).
REPLAY_TOPICS = ('/limu/imu/raw', '/gps/fix', '/gps/vel')
NODES = ('limu_damping.nodes.primary_processing', 'limu_damping.nodes.secondary_processing')


def cli(*args: str) -> None:
    """Run one ``limu-damping`` sub-command in a child process (its own DDS participant)."""
    cmd = [sys.executable, '-m', 'limu_damping.cli.main', *args]
    print('$ limu-damping ' + ' '.join(args), flush=True)
    subprocess.run(cmd, check=True)


def vehicle_params(out: Path, duration_s: float, stationary_s: float, outage: tuple) -> Path:
    """Parameter file of the vehicle run: simulator, primary and secondary sections."""
    import yaml

    doc = {'/**/rlg_simulator': {'ros__parameters': {
               'scenario': 'vehicle', 'duration_s': float(duration_s), 'seed': 1,
               'vehicle_initial_stationary_s': float(stationary_s),
               'gps_outage_windows_s': [float(outage[0]), float(outage[1])]}},
           '/**/primary_processing': {'ros__parameters': {}},
           # alignment within the stationary start; the IMU held 1 s behind the newest sample so
           # that a GPS fix racing the corrected IMU over DDS is still applied at its own stamp
           # (0.3 s, as in test_equivalence, let one fix through late on the loaded machine)
           '/**/secondary_processing': {'ros__parameters': {
               'alignment_duration_s': float(stationary_s - 5.0), 'imu_lag_s': 1.0}}}
    path = out / 'vehicle_params.yaml'
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def add_initial_position(params: Path, bag: Path) -> None:
    """The secondary node takes its initial position from parameters (offline ``process`` takes the
    first valid fix): write that fix into the parameter file."""
    import numpy as np
    import yaml

    from limu_damping.io.bag import BagReader

    with BagReader(bag) as r:
        fix = r.read_navsatfix('/gps/fix')
    ok = np.flatnonzero(np.all(np.isfinite(fix['lla']), axis=1) & (fix['status'] >= 0))
    lla0 = fix['lla'][ok[0]]
    doc = yaml.safe_load(params.read_text())
    doc['/**/secondary_processing']['ros__parameters'].update({
        'initial_lat_deg': float(np.degrees(lla0[0])), 'initial_lon_deg': float(np.degrees(lla0[1])),
        'initial_alt_m': float(lla0[2])})
    params.write_text(yaml.safe_dump(doc, sort_keys=False))


def run_live(bag: Path, rec_bag: Path, params: Path, rate: float, logdir: Path) -> dict:
    """Replay ``bag`` through the primary and secondary node processes, record their outputs.

    Returns a summary: messages the replayer published, what the recorder received per topic, the
    first navigation fix (the origin of the node's local ENU frame), exit codes, wall time.
    """
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import NavSatFix

    from limu_damping.io.bag import TOPICS
    from limu_damping.nodes.common import low_rate_qos
    from limu_damping.nodes.recorder import Recorder

    env = dict(os.environ)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    types = dict(TOPICS, **dict.fromkeys(('/limu/nav/gyro_bias', '/limu/nav/accel_bias'),
                                         'geometry_msgs/msg/Vector3Stamped'))
    rec = Recorder(context=ctx, topic_types=types,
                   parameter_overrides=[Parameter('bag', value=str(rec_bag)),
                                        Parameter('topics', value=' '.join(LIVE_TOPICS)),
                                        Parameter('qos_depth', value=20000)])
    first_fix: list = []
    rec.create_subscription(NavSatFix, '/limu/nav/fix',
                            lambda data: first_fix or first_fix.append(
                                deserialize_message(data, NavSatFix)), low_rate_qos(), raw=True)
    ex = EventsExecutor(context=ctx)
    ex.add_node(rec)
    procs, files = [], []
    summary: dict = {'rate': rate}
    t0 = time.monotonic()
    try:
        for module in NODES:
            f = open(logdir / f"{module.rsplit('.', 1)[1]}.log", 'w')
            files.append(f)
            procs.append(subprocess.Popen(
                [sys.executable, '-m', module, '--ros-args', '--params-file', str(params)],
                env=env, stdout=f, stderr=subprocess.STDOUT, text=True))
        # both nodes up (their publishers, and the secondary's GPS readers besides the recorder's,
        # in the graph) before the replay starts
        t_end = time.monotonic() + 60.0
        while time.monotonic() < t_end and not (
                all(rec.count_publishers(t) >= 1 for t in ('/limu/imu/corrected',
                                                           '/limu/nav/odometry'))
                and all(rec.count_subscribers(t) >= 2 for t in ('gps/fix', 'gps/vel'))):
            ex.spin_once(timeout_sec=0.05)
            if any(p.poll() is not None for p in procs):
                raise RuntimeError(f'a node exited at start-up; see {logdir}/*.log')
        rep_log = open(logdir / 'replay.log', 'w+')
        files.append(rep_log)
        rep = subprocess.Popen(
            [sys.executable, '-m', 'limu_damping.cli.main', 'replay', str(bag), '--rate', str(rate),
             '--topics', *REPLAY_TOPICS, '--no-clock', '--wait-for-subscribers', '1',
             '--wait-timeout', '30', '--ros-args', '-p', 'start_delay_s:=1.0'],
            env=env, stdout=rep_log, stderr=subprocess.STDOUT, text=True)
        procs.append(rep)
        t_play = time.monotonic()
        while rep.poll() is None:
            ex.spin_once(timeout_sec=0.05)
        summary['replay_rc'] = rep.returncode
        # drain the chain's tail until nothing new arrives for 1.5 s
        last, quiet = -1, time.monotonic()
        t_end = time.monotonic() + 30.0
        while time.monotonic() < t_end and time.monotonic() - quiet < 1.5:
            ex.spin_once(timeout_sec=0.05)
            n = sum(rec.received.values())
            if n != last:
                last, quiet = n, time.monotonic()
        summary['play_wall_s'] = time.monotonic() - t_play
        rep_log.seek(0)
        summary['published'] = {line.split()[2]: int(line.split()[1])
                                for line in rep_log.read().splitlines()
                                if line.startswith('published ')}
    finally:
        stop_processes(procs)
        ex.shutdown()
        rec.destroy_node()
        rclpy.try_shutdown(context=ctx)
        for f in files:
            f.close()
    summary['received'] = dict(rec.received)
    summary['wall_s'] = time.monotonic() - t0
    if first_fix:
        m = first_fix[0]
        summary['nav_origin_lla'] = [math.radians(m.latitude), math.radians(m.longitude),
                                     float(m.altitude)]
    return summary


def evaluation_bag(sim: Path, rec_bag: Path, out: Path, params: Path, live: dict) -> None:
    """The simulated bag's topics + the live outputs, and the parameters the nodes ran with."""
    from limu_damping.io.bag import BagReader, BagWriter
    from limu_damping.offline.process import PROCESSING_KEY, copy_topics, primary_values, secondary_values

    with BagReader(sim) as src, BagReader(rec_bag) as rec, BagWriter(out) as w:
        produced = [t for t in rec.topics if not t.startswith('/gps/')]
        copy_topics(src, w, [t for t in src.topics if t not in produced])
        copy_topics(rec, w, produced)
        for key, value in src.custom_data.items():
            w.set_custom_data(key, value)
        doc = {'primary': primary_values(params), 'secondary': secondary_values(params),
               'calibration_s': 600.0, 'source_bag': str(sim), 'live': live,
               'nav_origin_lla': live.get('nav_origin_lla')}
        w.set_custom_data(PROCESSING_KEY, json.dumps(doc, sort_keys=True, default=str))


def live_summary(live: dict, n_imu: int) -> list[str]:
    """Lines: the replay and what came out of the chain (drops)."""
    rec, pub = live['received'], live['published']
    n_raw = pub.get('/limu/imu/raw', 0)
    how = 'as fast as lossless' if live['rate'] == 0 else f"at {live['rate']:g}x"
    lines = [f'replayed {how}: {n_raw} raw IMU samples ({n_imu} in the bag) in '
             f"{live['play_wall_s']:.1f} s wall = {n_raw / 1000.0 / live['play_wall_s']:.2f}x "
             'real time (incl. the drain of the tail)']
    n_cor = rec.get('/limu/imu/corrected', 0)
    lines.append(f'corrected IMU recorded: {n_cor} (drops through replay -> primary: '
                 f'{n_imu - n_cor}); navigation solutions: {rec.get("/limu/nav/odometry", 0)}, '
                 f'drift epochs: {rec.get("/limu/drift", 0)}')
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--out', default='out/demo', help='output folder')
    ap.add_argument('--overwrite', action='store_true', help='replace an existing output folder')
    ap.add_argument('--quick', action='store_true', help='shorter scenarios')
    ap.add_argument('--rate', type=float, default=0.0,
                    help='replay rate factor of the live vehicle run (default 0: as fast as the '
                         'chain sustains without loss, flow control)')
    args = ap.parse_args(argv)
    out = Path(args.out)
    if out.exists():
        if not args.overwrite:
            print(f'demo: {out} exists; not overwriting (use --overwrite)', file=sys.stderr)
            return 1
        shutil.rmtree(out)
    out.mkdir(parents=True)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
    t_start = time.monotonic()
    vehicle_s, stationary_s, outage = (90.0, 35.0, (60.0, 10.0)) if args.quick else \
        (150.0, 45.0, (110.0, 15.0))
    static_s = 300 if args.quick else 900
    steps: list[tuple[str, float]] = []

    def step(name: str, t: float) -> None:
        steps.append((name, time.monotonic() - t))

    print(f'\n== 1. vehicle drive: {vehicle_s:g} s simulated (rest {stationary_s:g} s, GPS outage '
          f'{outage[1]:g} s at {outage[0]:g} s, GPS outliers) ==', flush=True)
    t = time.monotonic()
    params = vehicle_params(out, vehicle_s, stationary_s, outage)
    sim = out / 'vehicle_sim'
    cli('simulate', '--params', str(params), '--out', str(sim), '--no-progress')
    add_initial_position(params, sim)
    step('simulate vehicle', t)

    rate_text = 'as fast as lossless' if args.rate == 0 else f'{args.rate:g}x'
    print(f'\n== 2. live: replay ({rate_text}) -> primary -> secondary (separate processes over '
          'DDS), outputs recorded ==', flush=True)
    t = time.monotonic()
    logdir = out / 'live_logs'
    logdir.mkdir()
    live = run_live(sim, out / 'vehicle_live_recorded', params, args.rate, logdir)
    from limu_damping.io.bag import BagReader
    with BagReader(sim) as r:
        n_imu = r.topics['/limu/imu/raw'].count
    for line in live_summary(live, n_imu):
        print('  ' + line)
    if live.get('replay_rc') != 0:
        print(f'demo: the replay failed (exit {live.get("replay_rc")}); see {logdir}',
              file=sys.stderr)
        return 1
    evaluation_bag(sim, out / 'vehicle_live_recorded', out / 'vehicle_live', params, live)
    step(f'live pipeline ({vehicle_s:g} s, {rate_text}, recorded)', t)

    print('\n== 3. report of the live run ==', flush=True)
    t = time.monotonic()
    cli('report', str(out / 'vehicle_live'), '--out', str(out / 'vehicle_report'),
        '--title', f'Vehicle drive through the live pipeline ({vehicle_s:g} s replayed, '
        f'{rate_text})')
    step('report vehicle', t)

    print(f'\n== 4. bench test (paper): static {static_s} s at 1 kHz, offline ==', flush=True)
    t = time.monotonic()
    cli('simulate', '--scenario', 'static', '--duration', str(static_s), '--seed', '1',
        '--out', str(out / 'static_sim'), '--no-progress')
    # primary level only: the paper's claim is about the sensor level (the vehicle run has the
    # secondary), and the secondary pass over 900 s would double this step
    cli('process', str(out / 'static_sim'), '--out', str(out / 'static_proc'),
        '--calibration-s', str(static_s / 3), '--no-secondary', '--quiet')
    cli('report', str(out / 'static_proc'), '--out', str(out / 'static_report'),
        '--title', f'Static bench test, offline ({static_s} s)')
    step('static bench test (simulate, process, report)', t)

    print('\n== headline figures ==')
    for name, label in (('vehicle', 'vehicle (live)'), ('static', 'static (offline)')):
        m = json.loads((out / f'{name}_report' / 'metrics.json').read_text())
        na = m.get('not_available', {})
        for key in HEADLINE:
            v = m.get(key)
            if isinstance(v, (int, float)) and math.isfinite(v):
                print(f'  {label:17s} {key:40s} {v:.4g}')
            elif key in na:
                print(f'  {label:17s} {key:40s} n/a ({na[key]})')
    for line in live_summary(live, n_imu):
        print('  live: ' + line)
    print('\ntime per step (wall):')
    for name, s in steps:
        print(f'  {s:6.1f} s  {name}')
    print(f'\nreports: {out / "vehicle_report" / "report.html"} (live vehicle run) and '
          f'{out / "static_report" / "report.html"} (bench test); report.md, metrics.json and the '
          f'PNGs alongside')
    print(f'bags: {out / "vehicle_live"} (simulated inputs + live outputs), '
          f'{out / "vehicle_live_recorded"} (as recorded), {out / "static_proc"}')
    print(f'demo finished in {time.monotonic() - t_start:.0f} s')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
