"""Soak: a long simulated vehicle drive through the live pipeline, memory, drops, live == offline.

The chain, one OS process each: ``limu-damping replay`` (the ``bag_replay`` node, at ``--rate``)
-> ``primary_processing`` -> ``secondary_processing``; in this process a
:class:`~limu_damping.nodes.recorder.Recorder` writes what the nodes publish to a bag and a
subscription keeps the latest /diagnostics of each node. Printed:

* **resident memory** (``VmRSS`` of ``/proc/<pid>/status``) of each process, sampled every
  ``--sample-period`` s of wall time against the simulated time the primary has output (corrected
  Imu count / 1 kHz). Growth after warm-up: the value at the first sample past ``--warmup`` s of
  simulated time against the end and against the maximum after it, plus the least-squares slope in
  MB per simulated hour. Target: < 5 MB.
* **drops**, every hop counted from both ends: raw Imu / GPS published by the replayer (its
  ``published N topic`` lines) against received by the primary / secondary (their diagnostics
  counters ``samples_in``, ``imu_in``, ``gps_fix_in``, ``gps_vel_in``), corrected Imu published by
  the primary (``samples_out``) against received by the secondary and the recorder, odometry
  published by the secondary (``outputs``) against recorded; and the recorded outputs against
  the offline run's.
* **live == offline**: ``limu-damping process`` (:func:`limu_damping.offline.process.process_bag`, same
  params file) on the same bag is the reference; corrected Imu, drift and odometry are compared
  with the tolerances of test/test_equivalence.py, and the largest differences are printed.

The secondary's alignment is shortened to 8 s and it holds the IMU 0.3 s behind the newest sample
(``imu_lag_s``), as in test/test_equivalence.py and bench/bench_offline.py; the odometry the node
still holds when the input ends (that lag) is excluded from the comparison.

Every hop is RELIABLE + KEEP_LAST 10 000 (10 s at 1 kHz): a consumer more than 10 s behind loses
samples, so zero drops needs the chain to keep up with ``--rate`` on average. bench_offline.py found
2x lossless on this shared 2-core machine at load average 3-7; at load 9-14 (other jobs) 2x lost
55 % of the raw Imu, 1x lost none over 873 s in one run and 22 % over 780 s in another, 0.6x none:
choose the rate for the machine's load, or ``--flow on``: the replayer then holds the playback
whenever the chain lags 3 s of data, lossless at any rate (test/test_soak.py: 1x with it). Ctrl-C
on the replayer ends a run early; it is then compared
up to the last sample played. Usage: ``python bench/bench_soak.py --duration 3600 --rate 2`` (one
hour of data, ~30 min wall at 2x); test/test_soak.py runs :func:`soak` on 45 s at 1x, flow on.
"""
from __future__ import annotations

import argparse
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

from bench_live import ros_env, stop  # noqa: E402
from bench_offline import ALIGNMENT_S, IMU_LAG_S, simulate  # noqa: E402

NODES = {'primary': 'limu_damping.nodes.primary_processing',
         'secondary': 'limu_damping.nodes.secondary_processing'}
DIAG_NAMES = {'primary': 'primary_processing: gyro channels',
              'secondary': 'secondary_processing: navigation'}
OUT_TOPICS = ('/limu/imu/corrected', '/limu/drift', '/limu/nav/odometry')
IN_TOPICS = ('/limu/imu/raw', '/gps/fix', '/gps/vel')
IMU_RATE_HZ = 1000.0
# Tolerances of test/test_equivalence.py (reasons there): the corrected rates are the same core's
# increments divided by the same dt (1e-12 relative); navigation re-derives increments from rates
# (~1e-16 relative per sample), bounds far above that rounding and far below anything physical.
RATE_RTOL = 1e-12
POS_ATOL_M = 1e-9
VEL_ATOL_MPS = 1e-9
QUAT_ATOL = 1e-12
COV_RTOL = 1e-9
RSS_TARGET_MB = 5.0


def rss_kib(pid: int) -> int | None:
    """Resident set size of a process, KiB (``VmRSS`` of /proc/<pid>/status); None once gone."""
    try:
        with open(f'/proc/{pid}/status') as f:
            for line in f:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1])
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def write_params(bag: Path, path: Path) -> Path:
    """Params file of both nodes for a replay of ``bag`` that must equal ``process_bag``.

    The offline secondary starts from the first valid fix; the node from its parameters: give it
    exactly that fix (``yaml.safe_dump`` writes floats with ``repr``, which round-trips).
    """
    import yaml

    from limu_damping.io.bag import BagReader

    with BagReader(bag) as r:
        fix = r.read_navsatfix('/gps/fix')
    ok = np.flatnonzero(np.all(np.isfinite(fix['lla']), axis=1) & (fix['status'] >= 0))
    lla0 = fix['lla'][ok[0]]
    path.write_text(yaml.safe_dump({
        '/**/primary_processing': {'ros__parameters': {}},
        '/**/secondary_processing': {'ros__parameters': {
            'alignment_duration_s': ALIGNMENT_S, 'imu_lag_s': IMU_LAG_S,
            'initial_lat_deg': float(np.degrees(lla0[0])),
            'initial_lon_deg': float(np.degrees(lla0[1])), 'initial_alt_m': float(lla0[2])}}}))
    return path


def rss_growth(sim_s: np.ndarray, rss_mib: np.ndarray, warmup_s: float) -> dict:
    """Growth of one process's RSS after warm-up (MiB): end and max against the first sample at or
    after ``warmup_s`` of simulated time, and the least-squares slope per simulated hour."""
    after = np.flatnonzero(np.isfinite(rss_mib) & (sim_s >= warmup_s))
    if after.size < 2:
        return {'n': int(after.size), 'warm': np.nan, 'end': np.nan, 'max': np.nan,
                'growth_end': np.nan, 'growth_max': np.nan, 'slope_per_h': np.nan}
    x, y = sim_s[after], rss_mib[after]
    slope = np.polyfit(x, y, 1)[0] * 3600.0 if np.ptp(x) > 0 else np.nan
    return {'n': int(after.size), 'warm': float(y[0]), 'end': float(y[-1]), 'max': float(y.max()),
            'growth_end': float(y[-1] - y[0]), 'growth_max': float(y.max() - y[0]),
            'slope_per_h': float(slope)}


def compare_outputs(offline: Path, live: Path, t_last_imu_ns: int) -> dict:
    """Largest live-minus-offline differences of the outputs, and whether each is within the
    tolerances above, up to the last raw Imu stamp the live chain was given, ``t_last_imu_ns`` (the
    bag's last one, or earlier for a run stopped early): offline corrected Imu and drift after it
    and odometry later than ``t_last_imu_ns - imu_lag_s`` (still held by the node when the input
    ended) are left out."""
    from limu_damping.io.bag import BagReader

    res: dict = {}
    with BagReader(offline) as r:
        off_imu = r.read_imu('/limu/imu/corrected')
        off_drift = r.read_vector3('/limu/drift')
        keep = off_imu.t_ns <= t_last_imu_ns
        off_t, off_w, off_f = (off_imu.t_ns[keep], off_imu.angular_velocity[keep],
                               off_imu.linear_acceleration[keep])
        off_drift = {k: v[off_drift['t_ns'] <= t_last_imu_ns] for k, v in off_drift.items()}
        off_nav = r.read_odometry('/limu/nav/odometry')
    with BagReader(live) as r:
        live_imu = r.read_imu('/limu/imu/corrected')
        live_drift = r.read_vector3('/limu/drift')
        live_nav = r.read_odometry('/limu/nav/odometry')
    res['imu_counts'] = (int(live_imu.t_ns.size), int(off_t.size))
    same = live_imu.t_ns.size == off_t.size and np.array_equal(live_imu.t_ns, off_t)
    if same:
        d = np.abs(live_imu.angular_velocity - off_w)
        scale = np.abs(off_w)
        res['imu_rate_max_rel'] = float(np.max(d / np.maximum(scale, 1e-300)))
        res['imu_ok'] = bool(np.all(d <= RATE_RTOL * scale)
                             and np.array_equal(live_imu.linear_acceleration, off_f))
    else:
        res['imu_ok'] = False
    res['drift_counts'] = (int(live_drift['t_ns'].size), int(off_drift['t_ns'].size))
    same = (live_drift['t_ns'].size == off_drift['t_ns'].size
            and np.array_equal(live_drift['t_ns'], off_drift['t_ns']))
    res['drift_ok'] = bool(same and np.allclose(live_drift['xyz'], off_drift['xyz'],
                                                rtol=RATE_RTOL, atol=1e-18))
    held = off_nav['t_ns'] > t_last_imu_ns - int(round(IMU_LAG_S * 1e9))
    off_nav = {k: v[~held] for k, v in off_nav.items()}
    res['nav_counts'] = (int(live_nav['t_ns'].size), int(off_nav['t_ns'].size))
    res['nav_held_tail'] = int(held.sum())
    same = (live_nav['t_ns'].size == off_nav['t_ns'].size
            and np.array_equal(live_nav['t_ns'], off_nav['t_ns']))
    if same and off_nav['t_ns'].size:
        q_l, q_o = live_nav['quat_nb'], off_nav['quat_nb']
        q_l = q_l * np.sign(np.sum(q_l * q_o, axis=1))[:, None]      # q and -q: one attitude
        res['pos_max_m'] = float(np.max(np.abs(live_nav['pos_n'] - off_nav['pos_n'])))
        res['vel_max_mps'] = float(np.max(np.abs(live_nav['vel_b'] - off_nav['vel_b'])))
        res['quat_max'] = float(np.max(np.abs(q_l - q_o)))
        res['travel_m'] = float(np.ptp(off_nav['pos_n'][:, :2], axis=0).max())
        res['nav_ok'] = bool(
            res['pos_max_m'] <= POS_ATOL_M and res['vel_max_mps'] <= VEL_ATOL_MPS
            and res['quat_max'] <= QUAT_ATOL
            and np.allclose(live_nav['omega_b'], off_nav['omega_b'], rtol=RATE_RTOL, atol=1e-18)
            and all(np.allclose(live_nav[k], off_nav[k], rtol=COV_RTOL, atol=1e-15)
                    for k in ('pose_covariance', 'twist_covariance')))
    else:
        res['nav_ok'] = False
    res['equal'] = res['imu_ok'] and res['drift_ok'] and res['nav_ok']
    return res


class _Listener:
    """Recorder of the node outputs plus the latest /diagnostics values per node, in one context."""

    def __init__(self, bag: Path):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.experimental import EventsExecutor
        from rclpy.signals import SignalHandlerOptions

        from limu_damping.io.bag import TOPICS
        from limu_damping.nodes.common import low_rate_qos
        from limu_damping.nodes.recorder import Recorder

        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        # No rclpy signal handler: Ctrl-C must raise KeyboardInterrupt here so that the nodes are
        # stopped and the bag closed (rclpy's handler only shut the context down and the run went
        # on until the replayer ended).
        rclpy.init(context=self.ctx, signal_handler_options=SignalHandlerOptions.NO)
        # KEEP_ALL resource depth 20 000: the recorder never drops, it throttles the writer.
        self.rec = Recorder(context=self.ctx, parameter_overrides=[
            rclpy.parameter.Parameter('bag', value=str(bag)),
            rclpy.parameter.Parameter('topics', value=','.join(OUT_TOPICS)),
            rclpy.parameter.Parameter('qos_depth', value=20000)],
            topic_types={t: TOPICS[t] for t in OUT_TOPICS})
        self.diag: dict[str, dict[str, str]] = {}
        self.n_diag = dict.fromkeys(DIAG_NAMES, 0)
        names = {v: k for k, v in DIAG_NAMES.items()}

        def on_diag(msg):
            for st in msg.status:
                key = names.get(st.name)
                if key is not None:
                    self.diag[key] = {kv.key: kv.value for kv in st.values}
                    self.n_diag[key] += 1
        self.rec.create_subscription(DiagnosticArray, '/diagnostics', on_diag, low_rate_qos(50))
        self.ex = EventsExecutor(context=self.ctx)
        self.ex.add_node(self.rec)

    def spin_for(self, seconds: float, until=None) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end and not (until and until()):
            self.ex.spin_once(timeout_sec=0.02)

    def counter(self, node: str, key: str) -> int | None:
        v = self.diag.get(node, {}).get(key)
        return None if v is None else int(v)

    def close(self) -> None:
        self.ex.shutdown()
        self.rec.destroy_node()          # finalizes the bag
        self.rclpy.shutdown(context=self.ctx)


def _replay_counts(text: str) -> dict[str, int]:
    """``{topic: n}`` from the replayer's ``published N topic`` lines."""
    out = {}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == 'published':
            out[parts[2]] = int(parts[1])
    return out


def soak(duration_s: float, rate: float, work: Path, *, warmup_s: float = 120.0,
         sample_period_s: float = 5.0, seed: int = 3, domain: int | None = None,
         reuse: bool = False, flow_control: str = 'auto', log=print) -> dict:
    """Simulate ``duration_s`` of vehicle data, process it offline, replay it live at ``rate``;
    returns the RSS samples and growth, the hop counts and drops, and the comparison.

    ``flow_control`` is the replayer's (auto: on at rate 0 only; ``on`` at a rate > 0 plays at
    that rate while the chain keeps up and holds the playback when it falls 3 s of data behind:
    lossless whatever the load, at the cost of a slower run on a busy machine).

    ``reuse``: take the bag, params file and offline reference already in ``work`` (from an
    earlier run with the same duration and seed) instead of making them again."""
    from limu_damping.io.bag import BagReader
    from limu_damping.offline.process import process_bag

    env = ros_env(int(domain if domain is not None else os.environ.get('ROS_DOMAIN_ID', '20')))
    # This process's own context joins the same domain.
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID',
                                           'ROS_LOG_DIR')})
    work.mkdir(parents=True, exist_ok=True)
    bag, offline, params_file = work / 'sim', work / 'offline', work / 'params.yaml'
    reuse = reuse and bag.exists() and offline.exists() and params_file.exists()
    t = time.perf_counter()
    if not reuse:
        simulate(bag, duration_s, ALIGNMENT_S + 4.0, seed=seed)
        write_params(bag, params_file)
    with BagReader(bag) as r:
        n_in = {tp: r.topics[tp].count for tp in IN_TOPICS}
        t_imu = r.read_imu('/limu/imu/raw').t_ns
    log(f"  {'reused' if reuse else 'simulated'} {duration_s:g} s ({n_in['/limu/imu/raw']} Imu) "
        f'in {time.perf_counter() - t:.1f} s', flush=True)
    if not reuse:
        t = time.perf_counter()
        process_bag(bag, offline, params_file=params_file, variants=False, progress=False)
        log(f'  offline reference (limu-damping process, no variants) in '
            f'{time.perf_counter() - t:.1f} s', flush=True)

    live = work / 'live'
    shutil.rmtree(live, ignore_errors=True)          # this run's scratch output
    listener = _Listener(live)
    files = {k: open(work / f'{k}.log', 'w+') for k in (*NODES, 'replay')}
    procs = {k: subprocess.Popen([sys.executable, '-m', m, '--ros-args', '--params-file',
                                  str(params_file)], env=env, stdout=files[k],
                                 stderr=subprocess.STDOUT, text=True)
             for k, m in NODES.items()}
    samples: list[tuple[float, float, dict]] = []     # (wall s, simulated s output, {proc: KiB})
    rc = None
    t_wall0 = time.monotonic()
    try:
        # Ready handshake: both nodes report (/diagnostics) that their output writers have matched
        # their readers (corrected Imu: the secondary and the recorder; odometry: the recorder).
        def linked():
            return ((listener.counter('primary', 'output_subscribers') or 0) >= 2
                    and (listener.counter('secondary', 'odometry_subscribers') or 0) >= 1)
        listener.spin_for(120.0, until=lambda: linked()
                          or any(p.poll() is not None for p in procs.values()))
        if any(p.poll() is not None for p in procs.values()):
            raise RuntimeError('a node exited at start-up: ' + _tail(files))
        if not linked():
            raise RuntimeError("the nodes' outputs did not match their readers in 120 s: "
                               + _tail(files))
        procs['replay'] = subprocess.Popen(
            [sys.executable, '-m', 'limu_damping.cli.main', 'replay', str(bag), '--rate', str(rate),
             '--topics', *IN_TOPICS, '--wait-for-subscribers', '1', '--wait-topics', *IN_TOPICS,
             '--wait-timeout', '120',
             '--flow', flow_control],
            env=env, stdout=files['replay'], stderr=subprocess.STDOUT, text=True)
        rec = listener.rec.received
        t_wall0 = time.monotonic()
        # rate 0 (flow-controlled, as fast as the chain goes) runs at >= 1x on this machine
        t_end = t_wall0 + duration_s / (rate if rate > 0 else 1.0) * 1.5 + 120.0
        next_sample = t_wall0
        while time.monotonic() < t_end:
            if time.monotonic() >= next_sample:
                samples.append((time.monotonic() - t_wall0,
                                rec['/limu/imu/corrected'] / IMU_RATE_HZ,
                                {k: rss_kib(p.pid) for k, p in procs.items()}))
                next_sample += sample_period_s
                if len(samples) % max(1, int(300 / sample_period_s)) == 0:
                    s = samples[-1]
                    log(f'  [{s[0]:6.0f} s wall] {s[1]:7.0f} s simulated output; RSS MiB '
                        + ', '.join(f'{k} {v / 1024:.1f}' for k, v in s[2].items() if v),
                        flush=True)
            if procs['replay'].poll() is not None:
                break
            listener.spin_for(min(0.25, max(0.0, next_sample - time.monotonic())))
        rc = procs['replay'].poll()
        # Drain the chain's backlog: until nothing new is recorded for 2 s (at most 120 s).
        last, quiet, t_stop = -1, time.monotonic(), time.monotonic() + 120.0
        while time.monotonic() - quiet < 2.0 and time.monotonic() < t_stop:
            listener.spin_for(0.2)
            n = sum(rec.values())
            if n != last:
                last, quiet = n, time.monotonic()
        samples.append((time.monotonic() - t_wall0, rec['/limu/imu/corrected'] / IMU_RATE_HZ,
                        {k: rss_kib(p.pid) for k, p in procs.items() if k in NODES}))
        # Diagnostics published after the drain (1 s period): the final counters.
        seen = dict(listener.n_diag)
        listener.spin_for(10.0, until=lambda: all(listener.n_diag[k] >= seen[k] + 2
                                                  for k in DIAG_NAMES))
        wall = time.monotonic() - t_wall0
    finally:
        stop(list(procs.values()))
        received = dict(listener.rec.received)
        listener.close()
    logs = {}
    for k, f in files.items():
        f.flush()
        f.seek(0)
        logs[k] = f.read()
        f.close()
    published = _replay_counts(logs['replay'])
    c = listener.counter
    hops = [  # (what, sent, received)
        ('raw Imu: replay -> primary', published.get('/limu/imu/raw'), c('primary', 'samples_in')),
        # the replayer publishes the bag's /gps/* in its namespace (/limu)
        ('/gps/fix: replay -> secondary', published.get('/limu/gps/fix'),
         c('secondary', 'gps_fix_in')),
        ('/gps/vel: replay -> secondary', published.get('/limu/gps/vel'),
         c('secondary', 'gps_vel_in')),
        ('corrected Imu: primary -> secondary', c('primary', 'samples_out'),
         c('secondary', 'imu_in')),
        ('corrected Imu: primary -> recorder', c('primary', 'samples_out'),
         received['/limu/imu/corrected']),
        ('drift: primary -> recorder', c('primary', 'drift_epochs'), received['/limu/drift']),
        ('odometry: secondary -> recorder', c('secondary', 'outputs'),
         received['/limu/nav/odometry']),
    ]
    drops = sum(max(0, s - r) for _, s, r in hops if s is not None and r is not None)
    unknown = [h for h, s, r in hops if s is None or r is None]
    t0 = time.perf_counter()
    # A run stopped early (Ctrl-C on the replayer) is compared up to the last sample played.
    n_played = published.get('/limu/imu/raw') or t_imu.size
    truncated = n_played < t_imu.size
    comparison = compare_outputs(offline, live, int(t_imu[min(n_played, t_imu.size) - 1]))
    t_cmp = time.perf_counter() - t0
    wall_s = np.array([s[0] for s in samples])
    sim_s = np.array([s[1] for s in samples])
    rss = {k: np.array([np.nan if s[2].get(k) is None else s[2][k] / 1024 for s in samples])
           for k in (*NODES, 'replay')}
    growth = {k: rss_growth(sim_s, v, warmup_s) for k, v in rss.items() if k in NODES}
    return {'duration_s': duration_s, 'rate': rate, 'warmup_s': warmup_s, 'wall_s': wall,
            'achieved_rate': sim_s[-1] / wall_s[-1] if wall_s[-1] > 0 else np.nan,
            'replay_rc': rc, 'n_in': n_in, 'truncated': truncated, 'published': published,
            'received': received,
            'diag': listener.diag, 'hops': hops, 'drops': drops, 'unknown_hops': unknown,
            'comparison': comparison, 'compare_s': t_cmp, 'wall': wall_s, 'sim': sim_s,
            'rss_mib': rss, 'growth': growth, 'logs': logs}


def _tail(files) -> str:
    out = []
    for k, f in files.items():
        f.flush()
        f.seek(0)
        out.append(f'--- {k}\n{f.read()[-2000:]}')
    return '\n'.join(out)


def report(res: dict, log=print) -> None:
    """Print the figures of a :func:`soak` result."""
    log(f"  replay exit code {res['replay_rc']}; {res['wall_s']:.0f} s wall for "
        f"{res['duration_s']:g} s of data at rate {res['rate']:g} "
        f"(output achieved {res['achieved_rate']:.2f}x)")
    log('  resident memory (VmRSS, MiB) after warm-up '
        f"({res['warmup_s']:g} s simulated), target growth < {RSS_TARGET_MB:g} MB:")
    for k, g in res['growth'].items():
        log(f"    {k:10s} at warm-up {g['warm']:7.1f}  end {g['end']:7.1f}  max {g['max']:7.1f}  "
            f"growth end {g['growth_end']:+6.2f}  max {g['growth_max']:+6.2f}  slope "
            f"{g['slope_per_h']:+6.2f} MiB/h simulated  ({g['n']} samples)")
    r = res['rss_mib']['replay']
    if np.isfinite(r).any():
        log(f'    replay     first {r[np.isfinite(r)][0]:7.1f}  max {np.nanmax(r):7.1f}')
    log('  drops (sent - received per hop; counters from the replayer and /diagnostics):')
    for what, s, rcv in res['hops']:
        log(f"    {what:38s} {s!s:>9} -> {rcv!s:>9}  lost "
            f"{'?' if s is None or rcv is None else s - rcv}")
    log(f"  total dropped: {res['drops']}"
        + (f" (hops without a counter: {', '.join(res['unknown_hops'])})"
           if res['unknown_hops'] else ''))
    cmp_ = res['comparison']
    if res['truncated']:
        log(f"  replay stopped early: {res['published'].get('/limu/imu/raw')} of "
            f"{res['n_in']['/limu/imu/raw']} raw Imu played; compared up to the last one played")
    log(f"  live vs offline ({res['compare_s']:.0f} s to compare): corrected Imu "
        f"{cmp_['imu_counts'][0]}/{cmp_['imu_counts'][1]} "
        f"{'equal' if cmp_['imu_ok'] else 'DIFFERENT'}"
        + (f" (max rel {cmp_['imu_rate_max_rel']:.1e})" if 'imu_rate_max_rel' in cmp_ else '')
        + f"; drift {cmp_['drift_counts'][0]}/{cmp_['drift_counts'][1]} "
        f"{'equal' if cmp_['drift_ok'] else 'DIFFERENT'}; odometry "
        f"{cmp_['nav_counts'][0]}/{cmp_['nav_counts'][1]} (held tail {cmp_['nav_held_tail']}) "
        f"{'equal' if cmp_['nav_ok'] else 'DIFFERENT'}"
        + (f" (max |dpos| {cmp_['pos_max_m']:.1e} m, |dvel| {cmp_['vel_max_mps']:.1e} m/s, "
           f"|dq| {cmp_['quat_max']:.1e}; travelled {cmp_['travel_m']:.0f} m)"
           if 'pos_max_m' in cmp_ else ''))
    sd = res['diag'].get('secondary', {})
    late = {k: sd[k] for k in sorted(sd) if 'late' in k or 'stale' in k or 'reacq' in k
            or k in ('count_gaps_widened', 'count_imu_gaps', 'count_resets')}
    if late:
        # a GPS message that reaches the node after the IMU passed its stamp + imu_lag_s is applied
        # at a later epoch (gps_late): the one way live can differ from offline on clean input
        log('  secondary counters: ' + ', '.join(f'{k} {v}' for k, v in late.items()))
    ok = (res['drops'] == 0 and not res['unknown_hops'] and cmp_['equal'] and not res['truncated']
          and all(g['growth_max'] < RSS_TARGET_MB for g in res['growth'].values()))
    log(f"  verdict: {'PASS' if ok else 'FAIL'} (no drops, output equal to offline, RSS growth "
        f'< {RSS_TARGET_MB:g} MB after warm-up)')


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=3600.0, help='simulated drive, s')
    ap.add_argument('--rate', type=float, default=2.0,
                    help='replay rate factor (the fastest zero-drop one; ~2 here); 0 = as fast as the '
                         "chain goes (the replayer's flow control)")
    ap.add_argument('--warmup', type=float, default=300.0,
                    help='simulated seconds before the RSS reference sample')
    ap.add_argument('--sample-period', type=float, default=5.0, help='RSS sampling period, wall s')
    ap.add_argument('--flow', choices=('auto', 'on', 'off'), default='auto',
                    help="the replayer's flow control: on = lossless at any --rate (holds the "
                         'playback while the chain lags 3 s of data); auto = on at rate 0 only')
    ap.add_argument('--seed', type=int, default=3)
    ap.add_argument('--imu-lag', type=float, default=0.3,
                    help='secondary imu_lag_s: how late a GPS message may reach the node and still '
                         'be applied at its own stamp, s of data (default %(default)s)')
    ap.add_argument('--domain', type=int, default=int(os.environ.get('ROS_DOMAIN_ID', '20')))
    ap.add_argument('--work', help='scratch directory (default: a new one under /tmp, removed)')
    ap.add_argument('--csv', help='write the RSS samples (wall s, simulated s, MiB per process)')
    ap.add_argument('--reuse', action='store_true',
                    help='with --work: reuse the bag and offline reference of an earlier run')
    args = ap.parse_args()
    globals()['IMU_LAG_S'] = args.imu_lag      # read by params_file() and compare_outputs()
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix='bench_soak_'))
    print(f'load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores '
          '(shared machine: figures are noisy)')
    print(f'== soak: {args.duration:g} s vehicle drive, replay {args.rate:g}x -> primary -> '
          'secondary (separate processes)', flush=True)
    try:
        res = soak(args.duration, args.rate, work, warmup_s=args.warmup,
                   sample_period_s=args.sample_period, seed=args.seed, domain=args.domain,
                   reuse=args.reuse, flow_control=args.flow)
        if args.csv:
            keys = list(res['rss_mib'])
            rows = np.column_stack([res['wall'], res['sim']] + [res['rss_mib'][k] for k in keys])
            np.savetxt(args.csv, rows, delimiter=',', fmt='%.3f',
                       header='wall_s,simulated_s,' + ','.join(f'{k}_rss_mib' for k in keys))
        report(res)
        print(f'load average at end: {os.getloadavg()[0]:.2f}')
    finally:
        if not args.work:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
