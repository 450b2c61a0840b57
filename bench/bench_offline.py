"""Offline and replay throughput: ``limu-damping process`` on a 1 h, 1 kHz bag, and the highest
replay rate the live primary + secondary (separate processes) take without losing a message.

Part 1 (offline, target >= 20x real time):

* a vehicle bag of ``--duration`` s (default 3600) at 1 kHz is simulated (``limu-damping simulate``'s
  writer; the time is printed but not counted), or ``--bag`` is used;
* **end to end**: ``limu-damping process BAG --out DIR --quiet`` as its own process (read, primary
  main + free-run + open-loop variants, secondary, write), wall time and x real time, and its CPU
  time (user + system: on a shared machine the wall time includes waiting for a core, and the
  kernel's time zeroing fresh pages is part of the cost); the same with ``--no-variants`` (main
  pass + secondary only);
* **stage split**: :func:`limu_damping.offline.process.process_bag` without the variants in this
  process, its stage functions wrapped by timers: wall and CPU time of read, primary, secondary,
  write and the rest;
* **decode**: the first ``--decode-n`` Imu records decoded by the bulk numpy path
  (:func:`limu_damping.io.cdr.imu_bulk.decode_imu`) and by rosbags' per-message ``deserialize_cdr``, in
  the same run on the same bytes; messages/s and the ratio, and the two results compared.

Part 2 (replay, target >= 3x real time for the full pipeline): a ``--replay-duration`` s vehicle bag
(secondary alignment shortened to 8 s, as in test/test_equivalence.py) is replayed by ``bag_replay``
at each ``--rates`` factor into ``primary_processing`` and ``secondary_processing`` (each its own
process); rate 0 = as fast as lossless (the replayer's flow control). The probe in this process
subscribes only to the odometry (10 Hz) and /diagnostics (1 Hz) by default: a probe on the 1 kHz
streams would take ~0.1 ms of CPU per message from the same 2 cores and add a reader to serve
(``--full-probe`` subscribes to the raw and corrected IMU too). Zero drops means: the primary's
own counters (/diagnostics ``samples_in``, ``samples_out``) and the secondary's (``imu_in``) equal
the bag's IMU count, and the secondary published exactly the odometry stamps ``process_bag``
computes on the same bag (minus the ``imu_lag_s`` tail the node holds at the end). Achieved rate:
the replayer's own figure (bag time played / wall time from its first to its last message), and
for the whole chain bag span / (that wall time + how long the last odometry came after the
replayer's end).

The machine has 2 cores shared with other jobs: figures are noisy, compare runs made back to back.
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

IMU_LAG_S = 0.3
ALIGNMENT_S = 8.0


def simulate(out: Path, duration_s: float, stationary_s: float, seed: int = 1) -> float:
    """Write a vehicle bag; returns the wall time, s."""
    from limu_damping.cli.commands.simulate import write_bag
    from limu_damping.params.simulator import simulator_values

    values = simulator_values(overrides={'scenario': 'vehicle', 'duration_s': duration_s,
                                         'seed': seed, 'vehicle_initial_stationary_s': stationary_s})
    t0 = time.perf_counter()
    write_bag(values, out, progress=False)
    return time.perf_counter() - t0


def bag_span_s(bag: Path) -> tuple[float, int]:
    from limu_damping.io.bag import BagReader
    with BagReader(bag) as r:
        info = r.topics['/limu/imu/raw']
        return (r.end_ns - r.start_ns) * 1e-9, info.count


def end_to_end(bag: Path, work: Path, span_s: float, extra=()) -> float:
    import resource
    out = work / 'processed'
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, '-m', 'limu_damping.cli.main', 'process', str(bag), '--out',
                          str(out), '--quiet', '--overwrite', *extra],
                         capture_output=True, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    user, system = r1.ru_utime - r0.ru_utime, r1.ru_stime - r0.ru_stime
    if res.returncode:
        print(res.stdout, res.stderr)
        raise SystemExit('process failed')
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    size = sum(f.stat().st_size for f in out.iterdir()) / 1e9
    print(f"  limu-damping process {' '.join(extra) or '(default: with variants)'}: {wall:.1f} s "
          f"wall = {span_s / wall:.1f}x real time; CPU {user:.1f} s user + {system:.1f} s system = "
          f"{span_s / (user + system):.1f}x; {summary['samples']} samples, "
          f"{summary.get('secondary', {}).get('outputs', 0)} nav outputs, output bag {size:.2f} GB")
    shutil.rmtree(out)
    return wall


#: the functions of limu_damping.offline.process that make up each stage of process_bag
STAGES = {'read_imu_messages': 'read', 'read_gps_messages': 'read',
          'run_primary': 'primary', 'primary_published': 'primary',
          'run_secondary': 'secondary',
          'copy_topics': 'write', 'write_primary': 'write', 'write_secondary': 'write'}


def breakdown(bag: Path, work: Path, span_s: float) -> None:
    """:func:`~limu_damping.offline.process.process_bag` with ``variants=False`` in this process, its
    stage functions (:data:`STAGES`) wrapped by timers: wall and CPU time per stage (read, primary,
    secondary, write; the rest, input checks and bag open/close, as "other"). On a shared machine
    the wall times include waiting for a core; the CPU times do not."""
    from collections import defaultdict

    from limu_damping.offline import process as offline

    wall, cpu = defaultdict(float), defaultdict(float)
    originals = {name: getattr(offline, name) for name in STAGES}

    def timed(f, stage):
        def run(*args, **kwargs):
            t, c = time.perf_counter(), time.process_time()
            try:
                return f(*args, **kwargs)
            finally:
                wall[stage] += time.perf_counter() - t
                cpu[stage] += time.process_time() - c
        return run

    out = work / 'breakdown'
    try:
        for name, f in originals.items():
            setattr(offline, name, timed(f, STAGES[name]))
        t, c = time.perf_counter(), time.process_time()
        offline.process_bag(bag, out, variants=False, progress=False, overwrite=True)
        total, total_cpu = time.perf_counter() - t, time.process_time() - c
    finally:
        for name, f in originals.items():
            setattr(offline, name, f)
    shutil.rmtree(out)
    wall['other'] = total - sum(wall.values())
    cpu['other'] = total_cpu - sum(cpu.values())
    print(f'  stage split of process --no-variants in this process ({span_s:.0f} s of data):')
    for k in ('read', 'primary', 'secondary', 'write', 'other'):
        print(f'    {k:10s} wall {wall[k]:7.1f} s ({span_s / max(wall[k], 1e-9):8.1f}x real time)   '
              f'CPU {cpu[k]:7.1f} s ({span_s / max(cpu[k], 1e-9):8.1f}x)')
    print(f"    {'total':10s} wall {total:7.1f} s ({span_s / total:8.1f}x real time)   "
          f'CPU {total_cpu:7.1f} s ({span_s / total_cpu:8.1f}x)')


def decode(bag: Path, n: int) -> None:
    """Bulk numpy decode vs rosbags per-message deserialization on the same records."""
    from limu_damping.io.bag import TYPESTORE, BagReader
    from limu_damping.io.cdr import imu_bulk

    with BagReader(bag) as r:
        raws = [raw for _, _, _, raw in itertools.islice(r.raw_messages(['/limu/imu/raw']), n)]
        t = time.perf_counter()
        full = r.read_imu('/limu/imu/raw')
        t_full = time.perf_counter() - t
    best_bulk = best_ros = np.inf
    for _ in range(3):                          # best of 3: the machine is shared
        t = time.perf_counter()
        bulk = imu_bulk.decode_imu(raws)
        best_bulk = min(best_bulk, time.perf_counter() - t)
    m = min(n, 50_000)                          # rosbags is slow: a subset, same records
    for _ in range(2):
        t = time.perf_counter()
        msgs = [TYPESTORE.deserialize_cdr(raw, 'sensor_msgs/msg/Imu') for raw in raws[:m]]
        best_ros = min(best_ros, time.perf_counter() - t)
    w = np.array([[x.angular_velocity.x, x.angular_velocity.y, x.angular_velocity.z] for x in msgs])
    f = np.array([[x.linear_acceleration.x, x.linear_acceleration.y, x.linear_acceleration.z]
                  for x in msgs])
    ts = np.array([x.header.stamp.sec * 10**9 + x.header.stamp.nanosec for x in msgs])
    same = (np.array_equal(bulk.angular_velocity[:m], w)
            and np.array_equal(bulk.linear_acceleration[:m], f) and np.array_equal(bulk.t_ns[:m], ts)
            and bulk.frame_id == msgs[0].header.frame_id)
    print(f'  Imu decode of the same records: bulk numpy {len(raws) / best_bulk / 1e3:.0f} k msg/s '
          f'({len(raws)} records), rosbags deserialize_cdr {m / best_ros / 1e3:.1f} k msg/s '
          f'({m} records) -> {best_ros / m / (best_bulk / len(raws)):.0f}x; '
          f"results {'identical' if same else 'DIFFERENT'}")
    print(f'  BagReader.read_imu of the whole bag (MCAP read + bulk decode): '
          f'{full.t_ns.size / t_full / 1e3:.0f} k msg/s ({t_full:.1f} s)')


def offline_part(args, work: Path) -> None:
    print(f'== offline: limu-damping process on a {args.duration:g} s, 1 kHz vehicle bag')
    if args.bag:
        bag = Path(args.bag)
    else:
        bag = work / 'sim_1h'
        wall = simulate(bag, args.duration, 120.0)
        print(f'  simulated in {wall:.1f} s (not counted)')
    span_s, n = bag_span_s(bag)
    size = sum(f.stat().st_size for f in bag.iterdir()) / 1e9
    print(f'  bag: {n} Imu messages over {span_s:.0f} s, {size:.2f} GB')
    decode(bag, args.decode_n)
    end_to_end(bag, work, span_s)
    end_to_end(bag, work, span_s, ('--no-variants',))
    if not args.skip_breakdown:
        breakdown(bag, work, span_s)
    if not args.bag:
        shutil.rmtree(bag)


# ---------------------------------------------------------------------------------------- replay

def replay_part(args, work: Path) -> None:
    import yaml
    from bench_live import Probe, cpu_s, ros_env, stop

    from limu_damping.io.bag import BagReader
    from limu_damping.offline.process import process_bag

    env = ros_env(args.domain)
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID',
                                           'ROS_LOG_DIR')})
    print(f'== replay of a {args.replay_duration:g} s vehicle bag into primary -> secondary '
          '(separate processes)')
    bag = work / 'sim_replay'
    simulate(bag, args.replay_duration, ALIGNMENT_S + 4.0, seed=3)
    with BagReader(bag) as r:
        fix = r.read_navsatfix('/gps/fix')
        t_imu = r.read_imu('/limu/imu/raw').t_ns
    ok = np.flatnonzero(np.all(np.isfinite(fix['lla']), axis=1) & (fix['status'] >= 0))
    lla0 = fix['lla'][ok[0]]
    params_file = work / 'replay_params.yaml'
    params_file.write_text(yaml.safe_dump({
        '/**/primary_processing': {'ros__parameters': {}},
        '/**/secondary_processing': {'ros__parameters': {
            'alignment_duration_s': ALIGNMENT_S, 'imu_lag_s': IMU_LAG_S,
            'initial_lat_deg': float(np.degrees(lla0[0])),
            'initial_lon_deg': float(np.degrees(lla0[1])), 'initial_alt_m': float(lla0[2])}}}))
    ref = work / 'replay_ref'
    process_bag(bag, ref, params_file=params_file, variants=False, progress=False)
    with BagReader(ref) as r:
        nav_ref = r.read_odometry('/limu/nav/odometry')['t_ns']
    nav_ref = nav_ref[nav_ref <= t_imu[-1] - int(IMU_LAG_S * 1e9)]
    n_imu = t_imu.size
    best = None
    for rate in args.rates:
        probe = Probe(keys=None if args.full_probe else ('nav',), diagnostics=True)
        logs = [open(work / f'{m}_{rate:g}.log', 'w') for m in ('primary', 'secondary')]
        procs = [subprocess.Popen([sys.executable, '-m', f'limu_damping.nodes.{m}_processing',
                                   '--ros-args', '--params-file', str(params_file)], env=env,
                                  stdout=log, stderr=subprocess.STDOUT)
                 for m, log in zip(('primary', 'secondary'), logs)]
        probe.spin_for(30.0, until=lambda probe=probe: all(
            probe.node.count_publishers(t) for t in ('/limu/imu/corrected', '/limu/nav/odometry')))
        rep = subprocess.Popen(
            [sys.executable, '-m', 'limu_damping.cli.main', 'replay', str(bag), '--rate', str(rate),
             '--topics', '/limu/imu/raw', '/gps/fix', '/gps/vel', '--wait-for-subscribers',
             '2' if args.full_probe else '1',
             '--wait-timeout', '30',
             *(['--qos-depth', str(args.replay_qos_depth)] if args.replay_qos_depth else []),
             '--ros-args', '-p', 'start_delay_s:=1.0'],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        t_end = time.monotonic() + (args.replay_duration / rate if rate > 0 else
                                    args.replay_duration * 3) + 90.0
        cpu0 = last = None
        cpu_start = [cpu_s(p.pid) for p in procs]          # nodes idle, before the playback
        rep_cpu = 0.0
        while rep.poll() is None and time.monotonic() < t_end:
            probe.spin_for(0.25, until=lambda rep=rep: rep.poll() is not None)
            try:
                c = (time.monotonic(), [cpu_s(p.pid) for p in procs])
                rep_cpu = cpu_s(rep.pid)
            except (FileNotFoundError, ProcessLookupError):
                continue
            if cpu0 is None and (probe.log['raw'][0] or not args.full_probe):
                cpu0 = c
            last = c
        t_rep_end = time.monotonic()
        rep_out = rep.stdout.read() if rep.poll() is not None else ''
        played = [ln for ln in rep_out.splitlines() if ln.startswith('played ')]
        # Drain the chain's backlog: until no new output or counter change for 2.5 s (or 60 s).
        n_last, quiet, t_stop = -1, time.monotonic(), time.monotonic() + 60.0
        while time.monotonic() - quiet < 2.5 and time.monotonic() < t_stop:
            probe.spin_for(0.2)
            k = (len(probe.log['corrected'][0]), len(probe.log['nav'][0]),
                 json.dumps(probe.diag, sort_keys=True))
            if k != n_last:
                n_last, quiet = k, time.monotonic()
        cpu_end = [cpu_s(p.pid) for p in procs]
        stop(procs)
        if rep.poll() is None:
            rep.kill()
        for log in logs:
            log.close()
        raw_s, raw_t = probe.arrays('raw')
        cor_s, cor_t = probe.arrays('corrected')
        nav_s, nav_t = probe.arrays('nav')
        probe.close()
        diag = probe.diag
        prim = next((v for k, v in diag.items() if k.startswith('primary_processing')), {})
        sec = next((v for k, v in diag.items() if k.startswith('secondary_processing')), {})
        p_in, p_out = int(prim.get('samples_in', -1)), int(prim.get('samples_out', -1))
        s_in = int(sec.get('imu_in', -1))
        if played:                              # 'played B s of bag time in W s wall (Fx real time)'
            words = played[-1].split()
            bag_s, wall_s = float(words[1]), float(words[7])
            achieved = bag_s / wall_s
            tail = max(0.0, nav_t.max() - t_rep_end) if nav_s.size else float('nan')
            chain = bag_s / (wall_s + tail)
        else:
            achieved = chain = float('nan')
        lost_imu = max(n_imu - p_out, n_imu - s_in, n_imu - p_in)
        nav_u = np.unique(nav_s)
        lost_nav = np.setdiff1d(nav_ref, nav_u).size
        extra_nav = np.setdiff1d(nav_u, nav_ref).size
        cpu = ''
        if cpu0 is not None and last is not None and last[0] > cpu0[0]:
            dt = last[0] - cpu0[0]
            cpu = (f', CPU primary {100 * (last[1][0] - cpu0[1][0]) / dt:.0f} %, secondary '
                   f'{100 * (last[1][1] - cpu0[1][1]) / dt:.0f} %')
        per_msg = ', CPU per IMU message (whole run, incl. the drain): ' + ', '.join(
            f'{label} {1e6 * (b - a) / n_imu:.0f} us' for label, a, b in
            zip(('primary', 'secondary'), cpu_start, cpu_end)) + \
            f', replay {1e6 * rep_cpu / n_imu:.0f} us (incl. its start-up)'
        cpu += per_msg
        zero = lost_imu == 0 and lost_nav == 0 and extra_nav == 0
        probe_txt = (f'; the probe saw raw {np.unique(raw_s).size}, corrected '
                     f'{np.unique(cor_s).size}' if args.full_probe else '')
        print(f'  rate {rate:4g}x: replay achieved {achieved:.2f}x, whole chain {chain:.2f}x; '
              f'IMU {n_imu}: primary in {p_in} out {p_out}, secondary in {s_in} (lost {lost_imu}); '
              f'odometry {nav_u.size}/{nav_ref.size} (lost {lost_nav}, unexpected {extra_nav})'
              f"{cpu}{probe_txt}{'' if zero else '  <- drops'}", flush=True)
        if zero and (best is None or min(achieved, chain) > best):
            best = min(achieved, chain)
        if not zero and args.stop_at_first_drop:
            break
    print('  highest zero-drop rate (the smaller of replay-achieved and whole-chain): '
          f"{'none' if best is None else f'{best:.2f}x'} real time")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=3600.0, help='offline bag length, s')
    ap.add_argument('--bag', help='use this bag for the offline part instead of simulating one')
    ap.add_argument('--decode-n', type=int, default=200_000, help='Imu records for the decode race')
    ap.add_argument('--skip-breakdown', action='store_true')
    ap.add_argument('--skip-offline', action='store_true')
    ap.add_argument('--skip-replay', action='store_true')
    ap.add_argument('--replay-duration', type=float, default=30.0, help='replay bag length, s')
    ap.add_argument('--rates', type=float, nargs='+', default=[1.0, 1.5, 2.0, 2.5, 3.0],
                    help='rate factors; 0 = as fast as accepted (counts with the rate achieved)')
    ap.add_argument('--replay-qos-depth', type=int, default=None,
                    help="bag_replay's writer history (default: the replayer's own default)")
    ap.add_argument('--stop-at-first-drop', action='store_true')
    ap.add_argument('--full-probe', action='store_true',
                    help='the probe also subscribes to the raw and corrected IMU (costs CPU)')
    ap.add_argument('--domain', type=int, default=int(os.environ.get('ROS_DOMAIN_ID', '20')))
    ap.add_argument('--work', help='scratch directory (default: a new one under /tmp, removed)')
    args = ap.parse_args()
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix='bench_offline_'))
    work.mkdir(parents=True, exist_ok=True)
    print(f'load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores '
          '(shared machine: figures are noisy)')
    try:
        if not args.skip_offline:
            offline_part(args, work)
        if not args.skip_replay:
            replay_part(args, work)
    finally:
        if not args.work:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
