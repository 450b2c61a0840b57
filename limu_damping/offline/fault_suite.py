"""The fault-injection suite behind ``limu-damping faults`` and ``test/test_faults.py``.

One short simulated vehicle run (stationary start for the alignment, clean GPS) goes through an
emulation of the two nodes built from the *same* objects the nodes use -- their input paths
(:class:`~limu_damping.core.input.path.ImuInputPath`: the checks of
:mod:`limu_damping.core.input.health`, the stamp guard, the Imu interval rule; what the primary
publishes, :func:`~limu_damping.core.input.path.primary_published`), :class:`PrimaryProcessor`,
:class:`SecondaryProcessor` and the nodes' once-per-burst log (:class:`BurstLog`, on simulated time)
-- fed in blocks of ``block_s`` with GPS messages interleaved by their arrival time. The clean run is
computed once; every fault starts from a deep copy of the pipeline just before its window
(everything before is identical), runs to ``recovery_window_s`` after the window, and is compared
against the clean run and truth.

Measured per fault (:class:`FaultResult`):

* survived -- no exception, the navigation output continues after the fault, no NaN/Inf in any core
  output (the nodes additionally withhold non-finite samples);
* flagged -- the fault names the nodes logged from the fault start to 10 s after its end, the
  diagnostic level (WARN/ERROR) and message they give, and how many log lines (once per burst);
* worst error -- the largest horizontal position error against truth from the fault start to the end
  of its evaluation window (the clean run's over the same span for reference);
* recovery -- the time after the fault end from which the horizontal error stays within ``tol_m`` of
  the clean run's error up to the end of the window (0: never left it; None: not recovered).
"""
from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import numpy as np

from limu_damping.core.common.burst_log import BurstLog
from limu_damping.core.input.health import GpsInputCheck, diagnostic_level, diagnostic_message
from limu_damping.core.input.path import ImuInputPath, primary_published
from limu_damping.core.primary.processor import PrimaryProcessor
from limu_damping.core.secondary.error_model import position_error_enu
from limu_damping.core.secondary.processor import SecondaryProcessor
from limu_damping.core.sim.faults import FAULTS, Fault, GpsStream, combine, mutate_imu_fields
from limu_damping.core.stages import GpsEvents, GpsInput, PrimaryEvents, SecondaryImuEvents
from limu_damping.io.cdr import imu_wire
from limu_damping.params.primary import PrimaryConfig
from limu_damping.params.secondary import SecondaryConfig

__all__ = ['SuiteConfig', 'FaultResult', 'FaultSuite', 'default_faults', 'EXPECTED', 'COMBINATIONS',
           'RATE_CASES', 'markdown_table']

_NS = 1_000_000_000
#: a stretch longer than this without navigation output (10 Hz) after the fault end is a hole
_OUTPUT_HOLE_NS = 1_000_000_000

#: fault names the nodes must log for each fault (any one of them)
EXPECTED = {
    'imu_nan': {'nonfinite'}, 'imu_inf': {'nonfinite'}, 'dt_zero': {'duplicate'},
    'dt_negative': {'out_of_order'}, 'dt_huge': {'stamp_outlier'}, 'duplicate': {'duplicate'},
    'stamp_garbage': {'stamp_outlier'}, 'accel_bias_step': {'divergences'},
    'stamp_jitter': {'stamp_jitter'},
    'reorder': {'out_of_order'}, 'time_jump_back': {'time_jump', 'resets'},
    'gap_10ms': {'gap'}, 'gap_1s': {'gap'}, 'gap_60s': {'gap'},
    'spike': {'spike'}, 'spike_burst': {'spike'}, 'stuck_axis': {'stuck_axis'},
    'saturated_axis': {'saturated'}, 'wrong_frame_id': {'wrong_frame_id'},
    'imu_cov_nan': {'bad_covariance'}, 'imu_cov_negative': {'bad_covariance'},
    'imu_orientation_nan': {'nonfinite_orientation'}, 'oversized': {'oversized_message'},
    'malformed': {'malformed_message'}, 'gps_no_fix': {'gps_no_fix'}, 'gps_nan': {'gps_nonfinite'},
    'gps_jump_100m': {'gps_outlier'}, 'gps_step_20s': {'gps_outlier'},
    'gps_outage_300s': {'gps_outage'}, 'gps_late': {'gps_late'},
    # a fix more than gps_max_late_s behind the IMU is dropped as late (and named out of order)
    'gps_out_of_order': {'gps_out_of_order', 'gps_late'}, 'gps_cov_nan': {'gps_bad_covariance'},
    'gps_cov_negative': {'gps_bad_covariance'},
}
#: combinations run after the single faults: (label, ['name[:duration_s][@offset_s]', ...]),
#: overlapping but staggered so that no fault removes the samples of another (the spikes first:
#: after a gap the primary tests spikes against a short median only from the 5th sample on)
COMBINATIONS = [
    ('combo_spikes+imu_nan+gps_jump+gap_1s', ['spike_burst', 'gps_jump_100m@0.5', 'imu_nan@1.2',
                                              'gap_1s@2']),
    ('combo_gps_outage_60s+stuck_axis', ['gps_outage_300s:60', 'stuck_axis@10']),
    # the issue's cases the stage pipeline models (the rest: docs/reliability.md): an IMU dropout
    # longer than realign_gap_s in motion (case 1; at the end of a bag: test_reliability_secondary),
    # a backwards jump in the middle of a 0.2 s block (case 3), the re-alignment after such a
    # dropout with 100 ms lost every 2 s (case 10: the gaps are bridged)
    ('case1_imu_dropout_6s', ['gap_60s:6']),
    ('case3_jump_back_inside_a_block', ['time_jump_back@0.1']),
    ('case10_realign_with_100ms_lost_every_2s', ['gap_60s:6'] + [f'gap_1s:0.1@{k}'
                                                                 for k in range(8, 31, 2)]),
]
#: whole-run cases after the combinations (valid data a configuration must not turn into garbage):
#: label -> the factor the suite's IMU rate is divided by (increments summed over that many
#: samples), processed under the parameter tables' imu_rate_hz (0, auto) as the node decides it
#: (the issue's case 4: 100 Hz under a 1 kHz setting made every interval a gap)
RATE_CASES = {'case4_whole_run_at_100hz_rate_auto': 10}


@dataclass
class SuiteConfig:
    """The run the faults are injected into, and the evaluation rule."""

    seed: int = 1
    sensor_profile: str = 'navigation_rlg'   # config/profiles/: the simulated IMU and both levels
    stationary_s: float = 70.0           # vehicle at rest first: the secondary aligns over 60 s
    fault_start_s: float = 130.0         # every fault starts here (60 s into the drive)
    recovery_window_s: float = 60.0      # evaluated up to this long after the fault end
    tol_m: float = 1.0                   # recovered: horizontal error within this of the clean run's
    block_s: float = 0.2                 # IMU delivered in blocks of this much data
    flag_after_s: float = 10.0           # log lines up to this long after the fault end count


@dataclass
class FaultResult:
    """One row of the table (module docstring)."""

    name: str
    start_s: float
    end_s: float
    survived: bool
    nan_free: bool
    flagged: list
    level: str
    message: str
    log_lines: int
    events: int
    worst_err_m: float
    clean_worst_err_m: float
    recovery_s: float | None
    error: str = ''
    expected: set = field(default_factory=set)
    note: str = ''                       # e.g. 're-aligning' (no output yet after a reset)
    t_ns: np.ndarray = field(default=None, repr=False)      # output stamps and horizontal error
    h_err_m: np.ndarray = field(default=None, repr=False)   # (for the plot)
    flag_expected: bool = True           # False: valid data, nothing to flag (detected: 'n/a')

    @property
    def detected(self) -> bool:
        """The nodes named the fault (one of :data:`EXPECTED`), at level WARN or ERROR (True for
        valid data: nothing to detect)."""
        if not self.flag_expected:
            return True
        return bool(self.level in ('WARN', 'ERROR') and (not self.expected
                                                         or self.expected & set(self.flagged)))

    def row(self) -> dict:
        return {'fault': self.name, 'window_s': [round(self.start_s, 3), round(self.end_s, 3)],
                'survived': self.survived, 'nan_free': self.nan_free, 'detected': self.detected,
                'level': self.level, 'message': self.message, 'log_lines': self.log_lines,
                'events': self.events, 'worst_err_m': round(self.worst_err_m, 3),
                'clean_worst_err_m': round(self.clean_worst_err_m, 3),
                'recovery_s': None if self.recovery_s is None else round(self.recovery_s, 2),
                'error': self.error, 'note': self.note, 'flag_expected': self.flag_expected}


class _Lines:
    """A logger for :class:`BurstLog` that keeps the lines (sim time, level, text)."""

    def __init__(self, clock):
        self.clock = clock
        self.lines: list = []

    def warn(self, text):
        self.lines.append((self.clock(), 'warn', text))

    def error(self, text):
        self.lines.append((self.clock(), 'error', text))

    def info(self, text):
        self.lines.append((self.clock(), 'info', text))


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


class _Pipeline:
    """Both nodes' input paths on arrays (the per-message logic of ``primary_processing`` and
    ``secondary_processing``, applied block by block), with their events on one burst log."""

    def __init__(self, prim_cfg: PrimaryConfig, sec_cfg: SecondaryConfig, health_cfg: dict,
                 nominal_dt_ns: int, prim_gap_ns: int, sec_gap_ns: int):
        self.clock = _Clock()
        self.lines = _Lines(self.clock)
        self.log = BurstLog(self.lines, quiet_s=2.0, clock=self.clock)
        self.events: list = []                       # (t_s, kind)
        self.prim = PrimaryProcessor(prim_cfg)
        self.sec = SecondaryProcessor(sec_cfg)
        # the nodes' input paths (limu_damping/core/input/path.py): the primary's on the raw Imu,
        # the secondary's (stamp guard jump back 1 s) on the corrected one
        self.p1 = ImuInputPath(health_cfg, nominal_dt_ns, prim_gap_ns)
        self.p2 = ImuInputPath({**health_cfg, 'jump_back_s': 1.0}, nominal_dt_ns, sec_gap_ns)
        self.h1 = self.p1.health
        self.gps = GpsInputCheck(health_cfg)
        self.gps_input = GpsInput(self.gps)
        # the nodes' stages (limu_damping/core/stages.py): fault names of each processor call
        self.prim_events = PrimaryEvents()
        self.sec_events = SecondaryImuEvents()
        self.gps_events = GpsEvents()
        self.outs: list = []
        self.nan_outputs = 0
        self.n_withheld = 0
        self._frame_clean = 'limu_link'
        self.h1.check_fields(self._frame_clean)      # the node has seen the stream's frame_id
        self.gps.check_fix(0, [0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 0, '')   # and the GPS one
        self.gps.counts.clear()
        self.gps.t_last_fix = None

    def _event(self, kind: str) -> None:
        self.events.append((self.clock.t, kind))
        self.log.event(kind, kind, level='error' if diagnostic_level([kind]) == 'ERROR' else 'warn')

    # -- one block --------------------------------------------------------------------------------
    def feed(self, t, w, f, wall, msg_faults, gps: GpsStream, gps_idx) -> None:
        """IMU messages ``t`` (ns), rates ``w``, ``f`` (n, 3) arriving at ``wall`` (ns), their
        message-field faults ``msg_faults`` [(Fault, mask)], and the GPS messages ``gps_idx`` of
        ``gps`` that arrive before the block ends."""
        self.clock.t = float(wall[-1]) * 1e-9 if wall.size else self.clock.t
        # GPS first: they arrived before this block's last sample
        for k in gps_idx:
            self._gps_message(gps, int(k))
        n = t.size
        if n == 0:
            return
        # primary node: message fields (frame_id, size, covariances, orientation, malformed)
        ok = np.ones(n, bool)
        for fault, mask in msg_faults:
            for i in np.flatnonzero(mask):
                if fault.name == 'malformed':
                    ok[i] = False
                    self._event('malformed_message')
                    continue
                fields = mutate_imu_fields({'frame_id': self._frame_clean,
                                            'orientation': [0.0, 0.0, 0.0, 1.0],
                                            'orientation_covariance': [-1.0] + [0.0] * 8,
                                            'angular_velocity_covariance': [0.0] * 9,
                                            'linear_acceleration_covariance': [0.0] * 9}, fault)
                if imu_wire.oversized(fields['frame_id']):     # refused before decoding
                    ok[i] = False
                    self._event('oversized_message')
                    continue
                acc, kinds = self.h1.check_fields(fields['frame_id'], fields['orientation'],
                                                  fields['orientation_covariance'],
                                                  fields['angular_velocity_covariance'],
                                                  fields['linear_acceleration_covariance'])
                for kd in kinds:
                    self._event(kd)
                ok[i] &= acc
        t, w, f = t[ok], w[ok], f[ok]
        if t.size == 0:
            return
        r1 = self._node_input(self.p1, t, w, f)
        if len(r1) == 0:
            return
        dth, dv = r1.increments()
        self.prim_events.before(self.prim)
        out = self.prim.process(r1.t_ns, dth, dv)
        for kind in self.prim_events.after(self.prim):
            self._event(kind)
        if self.prim_events.new_spikes(self.prim):
            self._event('spike')
        if out.t_ns.size == 0:
            return
        # published: rate = corrected increment / the same interval; non-finite withheld
        ts, rs, as_, _, n_bad = primary_published(out.t_ns, out.dtheta_b, r1)
        if n_bad:
            self.n_withheld += n_bad
            self._event('nonfinite_output')
        # secondary node: values, stamp guard, interval rule, core
        r2 = self._node_input(self.p2, ts, rs, as_)
        if len(r2):
            d2th, d2v = r2.increments()
            self.sec_events.before(self.sec)
            self.sec.add_imu(r2.t_ns, d2th, d2v)    # gaps widened in the core
            for kind in self.sec_events.after(self.sec):
                self._event(kind)
            for k in self.gps.on_imu_arrays(r2.t_ns):
                self._event(k)
            for kind, _, _ in self.gps_events.poll(self.sec):
                self._event(kind)
        o = self.sec.outputs()
        if o.t_ns.size:
            fin = (np.isfinite(o.lla).all(axis=1) & np.isfinite(o.vel_n).all(axis=1)
                   & np.isfinite(o.quat_nb).all(axis=1))
            if not fin.all():
                self.nan_outputs += int((~fin).sum())
                self._event('nonfinite_output')
            self.outs.append((o.t_ns[fin], o.lla[fin]))

    def _node_input(self, path: ImuInputPath, t, w, f):
        """A node's value checks, stamp guard and interval rule on one block
        (:meth:`ImuInputPath.process`): the released samples; the faults it counted are events."""
        before = path.counts
        rel = path.process(t, w, f)
        after = path.counts
        for k in sorted(after):
            if after[k] != before.get(k, 0):
                self._event(k)
        return rel

    def _gps_message(self, g: GpsStream, k: int) -> None:
        t = int(g.t_ns[k])
        _, kinds = self.gps_input.fix(self.sec, t, g.lla[k], g.pos_var_enu[k], int(g.status[k]),
                                      newest_imu_ns=self.p2.prev_t_ns)
        for kd in kinds:
            self._event(kd)
        if g.has_vel[k]:
            _, kinds = self.gps_input.vel(self.sec, t, g.vel_n[k], g.vel_var[k],
                                          newest_imu_ns=self.p2.prev_t_ns)
            for kd in kinds:
                self._event(kd)

    def solution(self):
        if not self.outs:
            return np.zeros(0, np.int64), np.zeros((0, 3))
        return (np.concatenate([o[0] for o in self.outs]), np.concatenate([o[1] for o in self.outs]))


def _parse(name: str, start_s: float) -> Fault:
    """``'name'``, ``'name:duration_s'``, either with ``'@offset_s'`` after ``start_s``."""
    off = 0.0
    if '@' in name:
        name, o = name.split('@')
        off = float(o)
    if ':' in name:
        n, d = name.split(':')
        return Fault(n, start_s + off, float(d))
    return Fault(name, start_s + off)


def default_faults(start_s: float) -> list:
    """Every single fault of :data:`FAULTS` with its defaults, then :data:`COMBINATIONS`:
    ``[(label, [Fault, ...])]``."""
    runs = [(n, [Fault(n, start_s)]) for n in FAULTS]
    runs += [(label, [_parse(n, start_s) for n in names]) for label, names in COMBINATIONS]
    return runs


class FaultSuite:
    """Simulate once, run the clean pipeline once, then each fault from a snapshot."""

    def __init__(self, cfg: SuiteConfig | None = None, duration_s: float | None = None,
                 faults=None, progress=None, rate_cases=()):
        from limu_damping.core.sim.simulator import simulate_all
        from limu_damping.offline.process import (
            primary_config_of,
            primary_values,
            secondary_config_of,
            secondary_values,
        )
        from limu_damping.params import input_health as health_params
        from limu_damping.params.profiles import PROFILE_PARAM
        from limu_damping.params.simulator import SIMULATOR_SPECS, simulator_config
        from limu_damping.params.spec import spec_table, with_profile

        self.cfg = cfg or SuiteConfig()
        c = self.cfg
        self.runs = faults if faults is not None else default_faults(c.fault_start_s)
        self.rate_cases = list(rate_cases)
        unknown = [k for k in self.rate_cases if k not in RATE_CASES]
        if unknown:
            raise ValueError(f'unknown rate case {unknown[0]!r} (known: {", ".join(RATE_CASES)})')
        end = max([max(f.end_s for f in fl) for _, fl in self.runs] + [c.fault_start_s]) \
            + c.recovery_window_s + 1.0
        self.duration_s = float(duration_s or end)
        self.progress = progress
        t0 = time.perf_counter()
        profile = {PROFILE_PARAM: c.sensor_profile}
        sim_values = {'scenario': 'vehicle', 'duration_s': self.duration_s, 'seed': c.seed,
                      'vehicle_initial_stationary_s': c.stationary_s, 'gps_outlier_probability': 0.0,
                      'gps_outage_windows_s': [0.0, 0.0], **profile}
        sim_values = {**with_profile(spec_table(SIMULATOR_SPECS), 'rlg_simulator', {}, sim_values),
                      **sim_values}
        self.sim = simulate_all(simulator_config(sim_values))
        self.t_sim_s = time.perf_counter() - t0
        imu, gps = self.sim.imu, self.sim.gps
        self.dt_ns = int(imu.t_ns[1] - imu.t_ns[0])
        self.w = imu.dtheta_b / (self.dt_ns * 1e-9)        # what the simulator publishes
        self.f = imu.dv_b / (self.dt_ns * 1e-9)
        self.gps = GpsStream.from_simulator(gps)
        pv = primary_values(overrides=profile)
        lla0 = self.sim.truth.lla[0]
        sv = secondary_values(overrides=profile, gps_lla0=lla0)
        hv = health_params.default_values(gps=True)
        hv['imu_lag_s'] = sv['imu_lag_s']
        self._profile, self._hv = profile, hv
        self._mk = (primary_config_of(pv), secondary_config_of(sv), self._health_of(self.dt_ns, pv),
                    self.dt_ns, int(round(pv['gap_factor'] * self.dt_ns)),
                    int(round(sv['max_gap_s'] * 1e9)))
        self.block = max(int(round(c.block_s * _NS / self.dt_ns)), 1)

    def _health_of(self, dt_ns: int, pv: dict) -> dict:
        """The input checks' core configuration for a stream of period ``dt_ns``."""
        from limu_damping.params import input_health as health_params
        return health_params.to_core(self._hv, dt_ns * 1e-9, pv['time_jump_back_s'])

    # -- running ----------------------------------------------------------------------------------
    def _drive(self, pipe: _Pipeline, t, th, dv, wall, msg_faults, gps: GpsStream, t_stop_ns: int,
               gps_done: np.ndarray) -> None:
        """Feed samples (and GPS by arrival) up to wall time ``t_stop_ns``."""
        w = th / (self.dt_ns * 1e-9)
        f = dv / (self.dt_ns * 1e-9)
        n = int(np.searchsorted(wall, t_stop_ns, side='right'))
        order = np.argsort(gps.arrival_ns, kind='stable')
        arr = gps.arrival_ns[order]
        lo = 0
        for a in range(0, n, self.block):
            b = min(a + self.block, n)
            wend = int(wall[b - 1])
            hi = int(np.searchsorted(arr, wend, side='right'))
            idx = [int(order[j]) for j in range(lo, hi) if not gps_done[order[j]]]
            lo = max(lo, hi)
            gps_done[idx] = True
            mf = [(fl, m[a:b]) for fl, m in msg_faults]
            pipe.feed(t[a:b], w[a:b], f[a:b], wall[a:b], mf, gps, idx)
        pipe.sec.flush()

    def run(self) -> list:
        """Run the clean reference and every fault; returns the :class:`FaultResult` rows."""
        imu = self.sim.imu
        t_all, th_all, dv_all = imu.t_ns, imu.dtheta_b, imu.dv_b
        wall_all = t_all.copy()
        t0 = time.perf_counter()
        snap_s = min([min(f.start_s for f in fl) for _, fl in self.runs]
                     + [self.cfg.fault_start_s]) - 1.0
        snap_ns = int(round(snap_s * _NS))
        ks = int(np.searchsorted(t_all, snap_ns, side='right'))
        pipe = _Pipeline(*self._mk)
        g_done = np.zeros(self.gps.t_ns.size, bool)
        self._drive(pipe, t_all[:ks], th_all[:ks], dv_all[:ks], wall_all[:ks], [], self.gps,
                    int(wall_all[ks - 1]), g_done)
        self.snapshot = (copy.deepcopy(pipe), g_done.copy())
        self._drive(pipe, t_all[ks:], th_all[ks:], dv_all[ks:], wall_all[ks:], [], self.gps,
                    int(wall_all[-1]), g_done)
        self.clean = pipe
        self.clean_t, self.clean_h = self._h_error(*pipe.solution())
        self.t_clean_s = time.perf_counter() - t0
        results = []
        t0 = time.perf_counter()
        for label, faults in self.runs:
            results.append(self._one(label, faults, ks))
            if self.progress is not None:
                self.progress(results[-1])
        for label in self.rate_cases:
            results.append(self._rate_case(label))
            if self.progress is not None:
                self.progress(results[-1])
        self.t_faults_s = time.perf_counter() - t0
        return results

    def _rate_case(self, label: str) -> FaultResult:
        """A case of :data:`RATE_CASES`: the whole run at the suite's rate / factor, through a pipeline
        whose rate the node's rule decides from the first stamps under the parameter tables'
        imu_rate_hz (auto); evaluated against truth like a fault at the fault start (worst error
        and recovery over the same span as every fault, against the clean run at the full rate),
        flagged with everything the nodes logged over the whole run."""
        from limu_damping.core.common.imu_rate import probe_stamps, resolve_rate_hz
        from limu_damping.offline.process import primary_config_of, primary_values
        from limu_damping.params.primary import PRIMARY_SPECS

        c = self.cfg
        k = RATE_CASES[label]
        imu = self.sim.imu
        n = imu.t_ns.size // k * k
        t = imu.t_ns[k - 1:n:k]
        th = imu.dtheta_b[:n].reshape(-1, k, 3).sum(axis=1)
        dv = imu.dv_b[:n].reshape(-1, k, 3).sum(axis=1)
        table_rate = next(sp.default for sp in PRIMARY_SPECS if sp.name == 'imu_rate_hz')
        err, note = '', ''
        start = end = c.fault_start_s
        t_eval_end = min(end + c.recovery_window_s, self.duration_s - 1.0)
        pipe = None
        try:
            rate_hz, note = resolve_rate_hz(table_rate, probe_stamps(t))
            pv = dict(primary_values(overrides={**self._profile, 'imu_rate_hz': table_rate}),
                      imu_rate_hz=rate_hz)
            dt_ns = int(round(1e9 / rate_hz))
            _, sec_cfg, _, _, _, sec_gap = self._mk
            pipe = _Pipeline(primary_config_of(pv), sec_cfg, self._health_of(dt_ns, pv), dt_ns,
                             int(round(pv['gap_factor'] * dt_ns)), sec_gap)
            saved = self.dt_ns, self.block
            self.dt_ns, self.block = dt_ns, max(int(round(c.block_s * _NS / dt_ns)), 1)
            try:
                self._drive(pipe, t, th, dv, t.copy(), [], self.gps, int(t[-1]),
                            np.zeros(self.gps.t_ns.size, bool))
            finally:
                self.dt_ns, self.block = saved
            survived = True
        except Exception as exc:  # noqa: BLE001 - a crash (or a refusal) is a result here
            survived, err = False, f'{type(exc).__name__}: {exc}'
        if pipe is None:
            return FaultResult(label, 0.0, self.duration_s, False, True, [], 'OK', '', 0, 0,
                               float('nan'), float('nan'), None, err, set(), note, flag_expected=False)
        t_ns, lla = pipe.solution()
        t_ns, h = self._h_error(t_ns, lla)
        # the failure of the issue: every interval a gap (the input path's and the primary's own)
        note += f"; gaps: input {pipe.p1.counts.get('gap', 0)}, primary {pipe.prim.n_gaps}"
        note += f", secondary imu_gaps {pipe.sec.counts['imu_gaps']}"
        survived = survived and bool((t_ns > int(round(end * _NS))).any())
        nan_free = pipe.nan_outputs == 0 and pipe.n_withheld == 0
        worst, clean_worst, rec = self._evaluate(t_ns, h, start, end, t_eval_end)
        kinds = sorted({kd for _, kd in pipe.events})
        return FaultResult(label, 0.0, self.duration_s, survived, nan_free, kinds,
                           diagnostic_level(kinds), diagnostic_message(kinds), len(pipe.lines.lines),
                           len(pipe.events), worst, clean_worst, rec, err, set(), note, t_ns, h,
                           flag_expected=False)

    def _evaluate(self, t_ns, h, start, end, t_eval_end):
        """(worst error, the clean run's worst, recovery s) over [start, t_eval_end] (module docstring)
        -- without the output-hole rule of :meth:`_one`."""
        a_ns, b_ns = int(round(start * _NS)), int(round(t_eval_end * _NS))
        win = (t_ns >= a_ns) & (t_ns <= b_ns)
        hc = np.interp(t_ns, self.clean_t, self.clean_h)
        worst = float(h[win].max()) if win.any() else float('nan')
        cwin = (self.clean_t >= a_ns) & (self.clean_t <= b_ns)
        clean_worst = float(self.clean_h[cwin].max()) if cwin.any() else float('nan')
        post = (t_ns >= int(round(end * _NS))) & (t_ns <= b_ns)
        rec = None
        if post.any():
            bad = np.flatnonzero(post & (h > hc + self.cfg.tol_m))
            if bad.size == 0:
                rec = 0.0
            elif t_ns[bad[-1]] < t_ns[post][-1]:
                rec = (t_ns[bad[-1] + 1] - end * _NS) * 1e-9
        return worst, clean_worst, rec

    def _h_error(self, t_ns, lla):
        tr = self.sim.truth
        if t_ns.size == 0:
            return t_ns, np.zeros(0)
        # outputs share the truth grid; interpolate for any stamp off it
        ref = np.column_stack([np.interp(t_ns, tr.t_ns, tr.lla[:, i]) for i in range(3)])
        e = position_error_enu(lla, ref)
        return t_ns, np.hypot(e[:, 0], e[:, 1])

    def _one(self, label: str, faults: list, ks: int) -> FaultResult:
        c = self.cfg
        imu = self.sim.imu
        start = min(f.start_s for f in faults)
        end = max(f.end_s for f in faults)
        t_eval_end = min(end + c.recovery_window_s, self.duration_s - 1.0)
        expected = set().union(*(EXPECTED.get(f.name, set()) for f in faults))
        pipe, g_done = copy.deepcopy(self.snapshot[0]), self.snapshot[1].copy()
        n_ev0, n_lines0 = len(pipe.events), len(pipe.lines.lines)
        err = ''
        try:
            # the faulted remainder (stamps and values), its wall clock, and the GPS from the snapshot
            fs = combine(imu.t_ns[ks:], imu.dtheta_b[ks:], imu.dv_b[ks:], self.gps, faults, 0,
                         wall_ns=imu.t_ns[ks:])
            stop = int(round((t_eval_end + 1.0) * _NS))
            self._drive(pipe, fs.t_ns, fs.dtheta_b, fs.dv_b, fs.wall_ns, fs.msg_faults, fs.gps, stop,
                        np.isin(fs.gps.t_ns, self.gps.t_ns[g_done]) & (fs.gps.arrival_ns
                                                                        <= int(imu.t_ns[ks - 1])))
            survived = True
        except Exception as exc:  # noqa: BLE001 - a crash is a result here
            survived, err = False, f'{type(exc).__name__}: {exc}'
        t_ns, lla = pipe.solution()
        t_ns, h = self._h_error(t_ns, lla)
        # survived: no exception, and the navigation output goes on after the fault (or the
        # secondary is re-aligning after a reset: no output until it is done, by design)
        after = t_ns > int(round(end * _NS))
        note = ''
        if survived and not after.any() and pipe.sec.alignment.get('state') == 'aligning':
            note = 're-aligning'
        survived = survived and (bool(after.any()) or note == 're-aligning')
        nan_free = pipe.nan_outputs == 0 and pipe.n_withheld == 0
        worst, clean_worst, rec = self._evaluate(t_ns, h, start, end, t_eval_end)
        post = (t_ns >= int(round(end * _NS))) & (t_ns <= int(round(t_eval_end * _NS)))
        if post.any() and rec is not None:
            # no output is not "within tolerance": a hole in the output after the fault end (the
            # secondary re-aligning after a reset or a long gap) counts until the output is back
            seq = np.concatenate([[int(round(end * _NS))], t_ns[post]])
            holes = np.flatnonzero(np.diff(seq) > _OUTPUT_HOLE_NS)
            if holes.size:
                back_s = (seq[holes[-1] + 1] - end * _NS) * 1e-9
                rec = max(rec, back_s)
                hole_s = (seq[holes[-1] + 1] - seq[holes[-1]]) * 1e-9
                note = (note + '; ' if note else '') + f'no output for {hole_s:.1f} s (re-aligning)'
        # what the nodes said from the fault start to flag_after_s after its end
        ev = [k for (t, k) in pipe.events[n_ev0:] if start - 1e-9 <= t <= end + c.flag_after_s]
        lines = [ln for ln in pipe.lines.lines[n_lines0:] if start - 1e-9 <= ln[0] <= end + c.flag_after_s]
        kinds = sorted(set(ev))
        return FaultResult(label, start, end, survived, nan_free, kinds, diagnostic_level(kinds),
                           diagnostic_message(kinds), len(lines), len(ev), worst, clean_worst, rec,
                           err, expected, note, t_ns, h)


def _detected_text(r: FaultResult) -> str:
    return 'n/a' if not r.flag_expected else ('yes' if r.detected else 'NO')


def markdown_table(results, cfg: SuiteConfig, extra: str = '') -> str:
    """The table as Markdown (what ``limu-damping faults`` writes)."""
    out = ['# Fault-injection suite', '',
           f'Vehicle run, sensor profile {cfg.sensor_profile}, seed {cfg.seed}, stationary '
           f'{cfg.stationary_s:g} s, every fault from t = {cfg.fault_start_s:g} s; evaluated up to '
           f'{cfg.recovery_window_s:g} s after the fault end. Recovered: horizontal error back within '
           f"{cfg.tol_m:g} m of the clean run's and staying there. Flagged: fault names the nodes "
           f'logged up to {cfg.flag_after_s:g} s after the fault end (level as in /diagnostics).', '']
    if extra:
        out += [extra, '']
    out += ['| fault | window (s) | survived | NaN-free | detected | level | flagged (names) | log lines '
            '| worst err (m) | clean (m) | recovery (s) |',
            '|---|---|---|---|---|---|---|---|---|---|---|']
    for r in results:
        rec = 'no' if r.recovery_s is None else f'{r.recovery_s:.1f}'
        rec += f' ({r.note})' if r.note else ''
        out.append(f'| {r.name} | {r.start_s:g}–{r.end_s:g} | {"yes" if r.survived else "NO"} | '
                   f'{"yes" if r.nan_free else "NO"} | {_detected_text(r)} | {r.level} | '
                   f'{", ".join(r.flagged) or "-"} | {r.log_lines} | {r.worst_err_m:.2f} | '
                   f'{r.clean_worst_err_m:.2f} | {rec} |')
    for r in results:
        if r.error:
            out.append(f'\n{r.name}: {r.error}')
    return '\n'.join(out) + '\n'
