"""Live pipeline at 1 kHz over DDS, one OS process per node: CPU, latency, drops; replay rates.

Part 1 (live): ``rlg_simulator`` (real-time factor 1) -> ``primary_processing`` ->
``secondary_processing`` (each when its module imports). A probe in this process subscribes (raw,
no deserialization) to /limu/imu/raw, /limu/imu/corrected and /limu/nav/odometry and notes the
monotonic receive time of every stamp. Printed:

* CPU per node: (utime + stime) from ``/proc/<pid>/stat`` over the measured window / wall time
  (psutil is not installed), in % of one core; the probe's own share too.
* latency raw -> corrected and raw -> navigation: receive time of the output with stamp ``s`` minus
  receive time of the raw sample with stamp ``s``, both in the probe (one clock; the probe's own
  delivery delay largely cancels). Header stamps carry simulated time, not wall time, hence not
  ``receive - stamp``. p50/p99/max in ms. The times are those of the probe's callbacks: a
  backlog in the probe delays both ends and compresses the difference (a figure under a DDS
  hop, ~0.4 ms here, means the probe was behind and the true latency is larger).
  The simulator publishes 10 samples per 10 ms tick, so live raw samples arrive in bursts.
* drops: raw stamps missing inside the received range (gaps of the 1 ms grid), and raw samples
  with no corrected counterpart after the first corrected one.

Part 2 (replay): a static bag simulated in process is replayed by ``bag_replay`` (a process) into
the primary (and secondary) processes at increasing rate factors; for each, the raw samples that
came out corrected at the primary (the probe subscribes to the raw and corrected streams, for the
latency). The highest rate with zero drops is printed. The full-pipeline figure (a vehicle bag, the
secondary navigating, the nodes' own counters, odometry checked against ``process``, rate 0 = as
fast as lossless with the replayer's flow control) is ``bench/bench_offline.py --skip-offline``.

Figures on this 2-core machine shared with other jobs are noisy: compare runs made back to back.
The published figures are of 10 minutes (``--duration 600``); the default is 60 s.
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from limu_damping.cli.subprocesses import stop_processes

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

NODES = (('simulator', 'limu_damping.nodes.rlg_simulator'),
         ('primary', 'limu_damping.nodes.primary_processing'),
         ('secondary', 'limu_damping.nodes.secondary_processing'))
PROBE_TOPICS = {'raw': ('/limu/imu/raw', 'sensor_msgs/msg/Imu'),
                'corrected': ('/limu/imu/corrected', 'sensor_msgs/msg/Imu'),
                'nav': ('/limu/nav/odometry', 'nav_msgs/msg/Odometry')}
CLK_TCK = os.sysconf('SC_CLK_TCK')


def available(module: str) -> bool:
    """True when the node module exists (it is imported by its own process)."""
    return importlib.util.find_spec(module) is not None


def cpu_s(pid: int) -> float:
    """Utime + stime of a process, s (fields 14 and 15 of /proc/<pid>/stat)."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def ros_env(domain: int) -> dict:
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain)
    env.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='bench_live_log_'))
    return env


class Probe:
    """Raw subscriptions recording (stamp ns, receive monotonic s) per probe topic.

    ``keys`` selects the PROBE_TOPICS subscribed (default all); each 1 kHz subscription costs this
    process ~0.1 ms of CPU per message, taken from the same 2 cores as the chain, and adds a reader
    the publisher serves. ``diagnostics``: also keep the newest /diagnostics values per status
    name (``self.diag``), e.g. the nodes' own input/output counters.
    """

    def __init__(self, keys=None, diagnostics: bool = False):
        import rclpy
        from rclpy.experimental import EventsExecutor

        from limu_damping.nodes.bag_replay import message_class
        from limu_damping.nodes.common import stream_qos
        from limu_damping.nodes.recorder import stamp_from_cdr

        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node('bench_probe', context=self.ctx)
        self.log = {k: ([], []) for k in PROBE_TOPICS}
        self.diag: dict[str, dict[str, str]] = {}
        if diagnostics:
            from diagnostic_msgs.msg import DiagnosticArray

            def on_diag(msg):
                for st in msg.status:
                    self.diag[st.name] = {kv.key: kv.value for kv in st.values}
            self.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag,
                                          stream_qos(50))
        for key, (topic, msgtype) in PROBE_TOPICS.items():
            if keys is not None and key not in keys:
                continue
            stamps, times = self.log[key]

            def cb(data, _s=stamps.append, _t=times.append, _now=time.monotonic):
                _t(_now())
                _s(stamp_from_cdr(data))
            self.node.create_subscription(message_class(msgtype), topic, cb, stream_qos(5000),
                                          raw=True)
        self.ex = EventsExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def spin_for(self, seconds: float, until=None) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end and not (until and until()):
            self.ex.spin_once(timeout_sec=0.02)

    def reset(self) -> None:
        for s, t in self.log.values():
            s.clear()
            t.clear()

    def arrays(self, key):
        s, t = self.log[key]
        return np.array(s, np.int64), np.array(t)

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)


def latency_ms(probe: Probe, key: str, from_ns: int = 0) -> np.ndarray:
    """Receive(key with stamp s) - receive(raw with stamp s), ms, for stamps s >= ``from_ns``
    seen on both."""
    rs, rt = probe.arrays('raw')
    os_, ot = probe.arrays(key)
    if not rs.size or not os_.size:
        return np.zeros(0)
    first = {}
    for s, t in zip(rs.tolist(), rt.tolist()):
        first.setdefault(s, t)
    lat = [t - first[s] for s, t in zip(os_.tolist(), ot.tolist()) if s in first and s >= from_ns]
    return np.array(lat) * 1e3


def pct(x: np.ndarray) -> str:
    if not x.size:
        return 'n/a'
    return (f'p50 {np.percentile(x, 50):.2f}  p99 {np.percentile(x, 99):.2f}  '
            f'max {x.max():.2f} ms  (n={x.size})')


def start(module: str, env: dict, params: list[str]) -> subprocess.Popen:
    cmd = [sys.executable, '-m', module, '--ros-args'] + [a for p in params for a in ('-p', p)]
    # Logs to a file: a pipe nobody reads would block a chatty node once it fills.
    log = open(Path(env['ROS_LOG_DIR']) / f"{module.rsplit('.', 1)[1]}.{time.time_ns()}.log", 'w')
    return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, text=True)


def stop(procs) -> None:
    stop_processes(procs)


def live(args, env, chain) -> None:
    print(f'== live pipeline, {args.duration:g} s at 1 kHz: '
          f"{' -> '.join(label for label, _ in chain)} (separate processes)")
    probe = Probe()
    downstream = [start(m, env, []) for label, m in chain if label != 'simulator']
    probe.spin_for(3.0)                  # let the downstream nodes come up and discover
    sim = start('limu_damping.nodes.rlg_simulator', env,
                [f'duration_s:={args.duration}', 'real_time_factor:=1.0', 'seed:=5'])
    procs = [sim] + downstream
    labels = [label for label, _ in chain]
    # Measure CPU over the steady window: from 2 s after the start to the simulator's last
    # sample of /proc (read every 0.5 s: an exited process has no /proc entry any more).
    probe.spin_for(2.0)
    t0, c0 = time.monotonic(), [cpu_s(p.pid) for p in procs]
    p0 = time.process_time()
    last = [(t0, c, p0) for c in c0]
    t_end = t0 + args.duration + 30.0
    while sim.poll() is None and time.monotonic() < t_end:
        probe.spin_for(0.5, until=lambda: sim.poll() is not None)
        now, pt = time.monotonic(), time.process_time()
        for i, p in enumerate(procs):
            try:
                last[i] = (now, cpu_s(p.pid), pt)
            except (FileNotFoundError, ProcessLookupError):
                pass
    probe.spin_for(2.0)                  # the tail of the chain
    stop(downstream)
    print('CPU (% of one core over the steady window):')
    for label, a, (t1, b, _) in zip(labels, c0, last):
        print(f'  {label:10s} {100 * (b - a) / max(t1 - t0, 1e-9):5.1f} %  over {t1 - t0:.1f} s')
    t1, _, p1 = last[0]
    print(f"  {'probe':10s} {100 * (p1 - p0) / max(t1 - t0, 1e-9):5.1f} %  (this process: 3 raw "
          'subscriptions)')
    raw_s, raw_t = probe.arrays('raw')
    if raw_s.size:
        span = (raw_s.max() - raw_s.min()) // 1_000_000 + 1
        print(f'raw: {raw_s.size} received, first {raw_s.min() / 1e9:.3f} s, gaps in the 1 ms '
              f'grid: {span - np.unique(raw_s).size}, expected {int(args.duration * 1000)}')
        # the simulator's rate on the wire: samples over the span of their arrival times (a
        # starved probe receives in bursts; the span absorbs that, not a slow or drifting node)
        wall = raw_t.max() - raw_t.min()
        if wall > 0:
            print(f'simulator rate on the wire: {(raw_s.size - 1) / wall:.1f} Hz over {wall:.2f} s '
                  '(target 1000 Hz)')
    for key in ('corrected', 'nav'):
        s, _ = probe.arrays(key)
        if not s.size:
            print(f'{key}: none received')
            continue
        extra = ''
        if key == 'corrected':
            miss = np.setdiff1d(raw_s[raw_s >= s.min()], s)
            runs = int(np.sum(np.diff(miss) != 1_000_000)) + 1 if miss.size else 0
            extra = (f', raw samples without a corrected one: {miss.size} in {runs} gap(s)'
                     + (f', first at {miss[0] / 1e9:.3f} s' if miss.size else ''))
        print(f'{key}: {s.size} received{extra}')
        print(f'latency raw -> {key}: {pct(latency_ms(probe, key))}')
        print(f'  after the first {args.warmup:g} s (start-up, JIT): '
              f'{pct(latency_ms(probe, key, int(args.warmup * 1e9)))}')
        if key == 'corrected':
            late = miss[miss >= int(args.warmup * 1e9)]
            print(f'  raw samples without a corrected one after {args.warmup:g} s: {late.size}')
    probe.close()


def replay(args, env, chain) -> None:
    from limu_damping.core.sim.simulator import simulate_all
    from limu_damping.io.bag import BagWriter
    from limu_damping.params.simulator import simulator_config

    downstream = [] if args.no_chain else [(label, m) for label, m in chain
                                           if label != 'simulator']
    print(f'== replay of a {args.replay_duration:g} s bag into '
          f"{' -> '.join(label for label, _ in downstream) or 'the probe only'}")
    ch = simulate_all(simulator_config({'duration_s': args.replay_duration, 'scenario': 'static'}))
    bag = Path(tempfile.mkdtemp(prefix='bench_live_bag_')) / 'sim'
    with BagWriter(bag) as w:
        w.write_imu_increments(ch.imu.t_ns, ch.imu.dtheta_b, ch.imu.dv_b, 1e-3)
        w.write_navsatfix(ch.gps.t_ns, ch.gps.lla, ch.gps.sigma_pos_enu, ch.gps.status)
        w.write_twist_cov(ch.gps.t_ns, ch.gps.vel_n, ch.gps.sigma_vel)
    n_imu = ch.imu.t_ns.size
    end_key = 'corrected' if downstream else 'raw'
    best = best_warm = None
    for rate in args.rates:
        probe = Probe()
        procs = [start(m, env, []) for _, m in downstream]
        # The primary subscribes to the IMU topic, and so does the probe.
        rep = subprocess.Popen(
            [sys.executable, '-m', 'limu_damping.cli.main', 'replay', str(bag), '--rate', str(rate),
             '--wait-for-subscribers', str(1 + bool(downstream)), '--wait-timeout', '30'],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True)
        t0 = time.monotonic()
        cpu0 = last = None
        t_end = t0 + (args.replay_duration / rate if rate > 0 else args.replay_duration) + 60.0
        while rep.poll() is None and time.monotonic() < t_end:
            probe.spin_for(0.25, until=lambda rep=rep: rep.poll() is not None)
            try:
                c = (time.monotonic(), cpu_s(rep.pid), [cpu_s(p.pid) for p in procs])
            except (FileNotFoundError, ProcessLookupError):
                continue
            if cpu0 is None and probe.log['raw'][0]:
                cpu0 = c                     # playback has started (first raw sample seen)
            last = c
        wall = time.monotonic() - t0
        probe.spin_for(2.0)
        stop(procs)
        raw_s, raw_t = probe.arrays('raw')
        end_s, _ = probe.arrays(end_key)
        # Achieved rate factor: bag time span over the wall span of the raw arrivals.
        achieved = ((raw_s.max() - raw_s.min()) / 1e9 / (raw_t.max() - raw_t.min())
                    if raw_s.size > 1 else float('nan'))
        drops = n_imu - np.unique(end_s).size
        warm_ns = int(ch.imu.t_ns[0] + args.warmup * 1e9)
        drops_warm = int(np.sum(ch.imu.t_ns >= warm_ns)) - np.unique(end_s[end_s >= warm_ns]).size
        lat = latency_ms(probe, 'corrected', warm_ns) if downstream else np.zeros(0)
        print(f'rate {rate:5.1f}x (achieved {achieved:.2f}x): raw {raw_s.size}/{n_imu}, '
              f'{end_key} {np.unique(end_s).size}/{n_imu}, drops {drops} ({drops_warm} after '
              f'{args.warmup:g} s), replay process {wall:.1f} s wall (incl. start-up)'
              + (f'\n           raw->corrected after {args.warmup:g} s: {pct(lat)}'
                 if lat.size else ''))
        if cpu0 is not None and last is not None and last[0] > cpu0[0]:
            dt = last[0] - cpu0[0]
            print(f'           CPU during playback: bag_replay '
                  f'{100 * (last[1] - cpu0[1]) / dt:.1f} %'
                  + ''.join(f', {label} {100 * (b - a) / dt:.1f} %' for (label, _), a, b in
                            zip(downstream, cpu0[2], last[2])))
        probe.close()
        if drops == 0 and (best is None or achieved > best):
            best = achieved                  # rate 0 counts with the rate it achieved
        if drops_warm == 0 and (best_warm is None or achieved > best_warm):
            best_warm = achieved
        elif args.stop_at_first_drop and drops_warm:
            break
    print('highest rate factor with zero drops (achieved): '
          f'{"none" if best is None else f"{best:.2f}x"}; with zero drops after the first '
          f'{args.warmup:g} s: {"none" if best_warm is None else f"{best_warm:.2f}x"}')


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=60.0, help='live run, s (the published figures: 600)')
    ap.add_argument('--replay-duration', type=float, default=20.0, help='bag length, s')
    ap.add_argument('--rates', type=float, nargs='+', default=[1.0, 2.0, 3.0, 5.0, 8.0],
                    help='rate factors to try; 0 = as fast as the subscribers accept')
    ap.add_argument('--no-chain', action='store_true',
                    help='replay into the probe only (the replayer alone, no primary/secondary)')
    ap.add_argument('--stop-at-first-drop', action='store_true')
    ap.add_argument('--warmup', type=float, default=5.0,
                    help='simulated/bag seconds excluded from the steady-state figures')
    ap.add_argument('--skip-live', action='store_true')
    ap.add_argument('--skip-replay', action='store_true')
    ap.add_argument('--domain', type=int, default=int(os.environ.get('ROS_DOMAIN_ID', '15')))
    args = ap.parse_args()
    env = ros_env(args.domain)
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID',
                                           'ROS_LOG_DIR')})
    chain = [(label, m) for label, m in NODES if available(m)]
    missing = [label for label, m in NODES if not available(m)]
    if missing:
        print(f"not available yet (skipped): {', '.join(missing)}")
    print(f'load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores '
          '(shared machine: figures are noisy)')
    if not args.skip_live:
        live(args, env, chain)
    if not args.skip_replay:
        replay(args, env, chain)
    return 0


if __name__ == '__main__':
    sys.exit(main())
