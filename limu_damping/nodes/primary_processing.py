"""``primary_processing`` node: smoothed, drift-compensated gyro stream from the raw LIMU stream.

Thin shell over :class:`limu_damping.core.primary.processor.PrimaryProcessor` (the same object ``limu-damping
process`` runs over bags). Per message: Imu -> increments (rule of :mod:`limu_damping.core.common.imu_stream`)
-> ``process`` -> corrected Imu with the same stamp; per epoch: /limu/drift; periodically:
/diagnostics. Parameters: ``PRIMARY_SPECS`` with defaults from ``config/primary.yaml``.

Bad input (NaN/Inf, zero/negative interval, duplicated, out-of-order stamps, backwards jumps, gaps,
spikes) is handled by the core, counted in /diagnostics and logged once per burst; a corrected sample
is published only if it is finite.
"""
from __future__ import annotations

import math
import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu

from limu_damping.core.common.burst_log import BurstLog
from limu_damping.core.common.imu_rate import RateProbe, resolve_rate_hz
from limu_damping.core.input.health import (
    FAULT_TEXT,
    diagnostic_level,
    diagnostic_message,
    sanitize_covariance,
)
from limu_damping.core.input.path import ImuInputPath
from limu_damping.core.stages import PrimaryEvents
from limu_damping.io.cdr import imu_wire
from limu_damping.nodes import common
from limu_damping.params import input_health as health_params
from limu_damping.params import primary as primary_params
from limu_damping.params.exit_codes import BAD_INPUT, BadInputError
from limu_damping.params.lifetime import LIFETIME_SPECS
from limu_damping.params.profiles import SENSOR_PROFILE_SPEC
from limu_damping.params.spec import select_values, specs_with_yaml_defaults

NODE_NAME = 'primary_processing'


def node_specs() -> list:
    """The node's whole table with the spec defaults: the primary level's and the IMU input checks."""
    return ([SENSOR_PROFILE_SPEC] + list(primary_params.PRIMARY_SPECS)
            + list(health_params.IMU_HEALTH_SPECS) + list(LIFETIME_SPECS))


def _processor(config):
    """A :class:`~limu_damping.core.primary.processor.PrimaryProcessor` for ``config``.

    Imported on first use, once the parameters are resolved: a start-up refused for a bad parameter
    or parameter file exits before numba and scipy load (~2 s of CPU, far more on a busy machine).
    """
    from limu_damping.core.primary.processor import PrimaryProcessor
    return PrimaryProcessor(config)


class PrimaryProcessing(Node):
    """Subscribes the raw Imu, publishes the corrected Imu, the drift and diagnostics.

    Over the size guide on purpose: besides the wiring (parameters, the Imu subscription, three
    publishers, the feedback link) it reads the raw message's fields on the wire (frame, covariances,
    rate source) before any array exists, and its diagnostics are a flat key/value list with one
    line per counter that the tests, the report and an operator read; the processing is in the core
    (:mod:`limu_damping.core.stages`, :class:`~limu_damping.core.primary.processor.PrimaryProcessor`).
    """

    def __init__(self, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **common.in_default_namespace(node_kwargs))
        specs = specs_with_yaml_defaults(node_specs(), NODE_NAME, 'primary.yaml',
                                         common.parameter_overrides(self))
        self.params = common.NodeParams(self, specs, on_change=self._on_param_change)
        p = self.params.values
        common.checked_topics(self, p, [s.name for s in specs if s.name.endswith('_topic')])
        self.proc = _processor(primary_params.primary_config(
            select_values(primary_params.PRIMARY_SPECS, p)))
        self._warm_up()
        self.rate_hz = self.proc.config.stream.imu_rate_hz     # provisional with 0 (auto)
        self.nominal_dt_ns = int(round(1e9 / self.rate_hz))
        self.gap_ns = int(round(p['gap_factor'] * self.nominal_dt_ns))
        # the first messages wait until the rate is measured (auto) or checked (configured)
        self._rate_probe: RateProbe | None = RateProbe()
        self._probe_items: list = []
        self.rate_report = ''
        self.prev_t_ns: int | None = None
        self.last_t_ns = 0
        self.n_in = 0
        self.n_out = 0
        self.n_drift = 0
        self.n_nonfinite_output = 0
        self._param_pending: list[str] = []      # runtime changes not yet seen by a sample
        self.param_from_ns: dict[str, int] = {}  # name -> stamp of the first sample processed after
        self.frame_id = ''
        self.log = BurstLog(self.get_logger())
        # input checks the core does not make (frame_id, size, covariances, stuck/saturated axis,
        # stamps inconsistent with the timeline): limu_damping/core/input/health.py
        # (the same path limu-damping process runs over a bag: limu_damping/core/input/path.py)
        hcfg = health_params.to_core(p, 1.0 / self.rate_hz, p['time_jump_back_s'])
        self.imu_path = ImuInputPath(hcfg, self.nominal_dt_ns, self.gap_ns)
        self.health, self.guard = self.imu_path.health, self.imu_path.guard
        self.n_malformed = 0
        self.n_oversized = 0
        self._frame_ok_raw = None
        self._fields_ok_raw = None
        self._n_since_spikes = 0
        self.events = PrimaryEvents()            # fault names of each processor call
        qos = common.stream_qos(p['qos_depth'])
        self.pub_imu = self.create_publisher(Imu, p['output_topic'], qos)
        self.pub_drift = self.create_publisher(Vector3Stamped, p['drift_topic'], common.low_rate_qos())
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', common.low_rate_qos())
        # raw: the 1 kHz path reads and patches the CDR bytes (io/cdr/imu_wire.py), ~0.1 ms less CPU
        # per message than rclpy's message objects; same numbers as _on_imu
        self.sub = self.create_subscription(Imu, p['input_topic'], self._on_imu_raw, qos, raw=True)
        self._frame_raw = None
        self.diag = common.DiagnosticsSchedule(p['diagnostics_period_s'], self._publish_diagnostics)
        self.diag_timer = self.create_timer(p['diagnostics_period_s'], self.diag.publish)
        if p['end_with_input_s'] > 0.0:
            self.done = common.EndWithInput(self, self.sub.topic_name, p['end_with_input_s'],
                                            lambda: self.n_in + len(self._probe_items)).done
        else:
            from rclpy.task import Future
            self.done = Future()                 # completed only by a start-up error (rate)
        self.feedback = None
        if p['feedback_enabled']:
            self._start_feedback(p)
        self.nav_latitude_rad = float('nan')
        self.n_attitude_msgs = 0
        if p['attitude_from_secondary']:
            self._start_attitude_link(p)
        self.get_logger().info(
            f'primary processing {self.sub.topic_name} -> {self.pub_imu.topic_name} '
            f"+ {self.pub_drift.topic_name}: N={p['window_length']}, "
            f"degree {p['degree_min']}..{p['degree_max']}, epoch {p['epoch_s']} s, "
            f"K_omega={p['K_omega']}, attitude from {p['attitude_source']}")

    def destroy_node(self) -> None:
        # the run's counts in the log: a launch (or its test) sees what went through
        self.get_logger().info(f'primary processing: samples in {self.n_in}, out {self.n_out}, '
                               f'drift epochs {self.n_drift}')
        super().destroy_node()

    def _warm_up(self) -> None:
        """Build the smoother's cached weights now: the first sample would otherwise take ~1 s, a
        backlog of 1000 messages at 1 kHz."""
        spare = _processor(self.proc.config)
        spare.process(np.array([1], np.int64), np.zeros((1, 3)), np.zeros((1, 3)))

    # -- the secondary's attitude as fixes for the invariant (core/primary/attitude.py) -----------------
    def _start_attitude_link(self, p) -> None:
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import NavSatFix
        qos = common.low_rate_qos()
        self.create_subscription(Odometry, p['nav_odometry_topic'], self._on_nav_odometry, qos)
        self.create_subscription(NavSatFix, p['nav_fix_topic'], self._on_nav_fix, qos)

    def _on_nav_fix(self, msg) -> None:
        lat = float(msg.latitude)
        if math.isfinite(lat) and abs(lat) <= 90.0:
            self.nav_latitude_rad = math.radians(lat)

    def _on_nav_odometry(self, msg) -> None:
        from limu_damping.core.primary.attitude import fix_from_navigation  # loaded by _processor
        try:
            o = common.odometry_to_arrays(msg)
            self.n_attitude_msgs += 1
            # the checks (stale, not finite, against the levelling) are the core's, at the epoch close
            self.proc.add_attitude_fix(fix_from_navigation(o['t_ns'], o['quat_nb'], o['pose_covariance'],
                                                           o['vel_b'], self.nav_latitude_rad))
        except Exception as exc:  # noqa: BLE001 - a message must never take the node down
            self.log.event('internal_error', f'attitude message dropped: {exc!r}', level='error')

    # -- tight coupling (limu_damping/nodes/feedback.py) ---------------------------------------------
    def _start_feedback(self, p) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus

        from limu_damping.core.common.coupling import PrimaryFeedback
        from limu_damping.nodes import feedback
        self._fb_mod = feedback
        self.feedback = PrimaryFeedback()
        qos = feedback.feedback_qos()
        self.pub_echo = self.create_publisher(DiagnosticStatus, p['feedback_echo_topic'], qos)
        sub = self.create_subscription(DiagnosticStatus, p['feedback_request_topic'],
                                       self._on_request, qos)
        self.get_logger().info(f'tight coupling: requests {sub.topic_name}, echo '
                               f'{self.pub_echo.topic_name}')
        self.create_timer(1.0, self._publish_echo)      # periodic re-echo (a restarted secondary)
        self._publish_echo()                            # start-up echo: nothing applied

    def _on_request(self, msg) -> None:
        try:
            self.feedback.on_request(*self._fb_mod.decode_request(msg))
        except ValueError as exc:
            self.log.event('feedback_bad_request', f'feedback request ignored: {exc}')

    def _publish_echo(self) -> None:
        self.pub_echo.publish(self._fb_mod.encode_echo(self.feedback.echo()))

    def _apply_feedback(self, t_ns: int) -> None:
        if self.feedback.apply(self.proc, t_ns):
            self._publish_echo()

    # ------------------------------------------------------------------------------------------
    def _on_param_change(self, name, value) -> None:
        # Validated by NodeParams; only specs with read_only=False reach here.
        # Runs in the executor between two message callbacks: a sample boundary.
        if name == 'smoothing_bypass':
            self.proc.set_bypass(bool(value))
        elif name == 'K_omega':
            self.proc.set_K_omega(value)         # used from the next epoch close
        self._param_pending.append(name)
        self.get_logger().info(f'parameter {name} set to {value}')

    def _on_imu(self, msg: Imu) -> None:
        try:
            self.diag.poll()
            self._handle(msg)
        except Exception as exc:  # noqa: BLE001 - a message must never take the node down
            self.log.event('internal_error', f'sample dropped after an internal error: {exc!r}',
                           level='error')

    def _on_imu_raw(self, data: bytes) -> None:
        try:
            self.diag.poll()
            view, msg, fault, detail = imu_wire.decode(data)
            if view is None:
                if msg is not None:            # not the little-endian layout: decoded by rclpy
                    self._handle(msg)
                else:
                    self.n_oversized += fault == 'oversized_message'
                    self.n_malformed += fault == 'malformed_message'
                    self._input_fault(fault, detail)
                return
            if view.frame_id_raw != self._frame_raw:
                self._frame_raw = view.frame_id_raw
                self.frame_id = view.frame_id_raw.decode('utf-8', 'replace')
            src = self._check_wire_fields(view)
            if src is not None:
                self._check_sample(view.t_ns, src, view.gyro, view.accel)
        except Exception as exc:  # noqa: BLE001 - a message must never take the node down
            self.log.event('internal_error', f'sample dropped after an internal error: {exc!r}',
                           level='error')

    def _handle(self, msg: Imu) -> None:
        self.frame_id = msg.header.frame_id
        ok, kinds = self.health.check_fields(msg.header.frame_id, list(_quat(msg.orientation)),
                                             msg.orientation_covariance,
                                             msg.angular_velocity_covariance,
                                             msg.linear_acceleration_covariance)
        for k in kinds:
            self._input_fault(k, f'stamp {common.ns_from_time(msg.header.stamp)} ns')
        if not ok:
            return
        if kinds:
            _sanitize(msg)
        w, a = msg.angular_velocity, msg.linear_acceleration
        self._check_sample(common.ns_from_time(msg.header.stamp), msg, (w.x, w.y, w.z),
                           (a.x, a.y, a.z))

    # -- input checks (limu_damping/core/input/health.py) -----------------------------------------
    def _input_fault(self, kind: str, detail: str) -> None:
        self.log.event(kind, f'{FAULT_TEXT.get(kind, kind)} ({kind}): {detail}',
                       level='error' if diagnostic_level([kind]) == 'ERROR' else 'warn')

    def _check_wire_fields(self, view):
        """The view, or a sanitized typed message when its orientation/covariances are bad, or None
        when the message is rejected (frame_id). Cheap on good input: one unpack and a sum."""
        if view.frame_id_raw != self._frame_ok_raw:
            ok, kinds = self.health.check_fields(self.frame_id)
            for k in kinds:
                self._input_fault(k, f'frame_id {self.frame_id[:40]!r} at stamp {view.t_ns} ns')
            if not ok:
                return None
            self._frame_ok_raw = view.frame_id_raw       # the expected (or first) frame_id
        key = view.checked_fields_key()
        if key == self._fields_ok_raw:           # the same fields as the last good message
            return view
        if view.fields_plainly_valid():
            self._fields_ok_raw = key
            return view
        msg = deserialize_message(view.data, Imu)
        ok, kinds = self.health.check_fields(self.frame_id, list(_quat(msg.orientation)),
                                             msg.orientation_covariance,
                                             msg.angular_velocity_covariance,
                                             msg.linear_acceleration_covariance)
        if not kinds:
            return view                          # non-finite data only: the core rejects it
        for k in kinds:
            self._input_fault(k, f'stamp {view.t_ns} ns')
        _sanitize(msg)
        return msg

    def _decide_rate(self) -> None:
        """The probe is complete: the rate from its stamps (auto) or the configured one checked
        against them (core/common/imu_rate.py; an error ends the node with exit code 2), then the
        held messages go through."""
        probe, items = self._rate_probe, self._probe_items
        self._rate_probe, self._probe_items = None, []
        p = self.params.values
        try:
            rate, self.rate_report = resolve_rate_hz(p['imu_rate_hz'], probe.t_ns)
        except BadInputError as exc:
            print(f'{NODE_NAME}: error: {exc}', file=sys.stderr, flush=True)
            self.get_logger().error(str(exc))
            self.log.event('rate_mismatch', str(exc), level='error')
            if not self.done.done():
                self.done.set_result(BAD_INPUT)
            return
        self.get_logger().info(self.rate_report)
        if rate != self.rate_hz:
            v = dict(select_values(primary_params.PRIMARY_SPECS, p), imu_rate_hz=rate)
            self.proc = _processor(primary_params.primary_config(v))
            self.rate_hz = rate
            self.nominal_dt_ns = int(round(1e9 / rate))
            self.gap_ns = int(round(p['gap_factor'] * self.nominal_dt_ns))
            self.imu_path.set_rate(self.nominal_dt_ns, self.gap_ns)
        for item in items:
            self._check_sample(*item)

    def _check_sample(self, t_ns: int, src, w, a) -> None:
        """Saturated/stuck axis (rejected), the stamp guard and the interval rule
        (:meth:`ImuInputPath.push`), then the core (the first messages wait for the rate)."""
        if self._rate_probe is not None:
            self._probe_items.append((t_ns, src, w, a))
            if self._rate_probe.add(t_ns):
                self._decide_rate()
            return
        if self.done.done():
            return                               # ending after a start-up error
        jitter = self.imu_path.jitter.counts
        n_jitter = jitter['stamp_jitter']
        fault, released = self.imu_path.push(t_ns, w, a, src)
        if fault:
            self.n_in += 1                      # treated as lost (the core sees a gap)
            if fault == 'stamp_outlier':
                self._input_fault(fault, f'stamp(s) inconsistent with the timeline dropped (at {t_ns} ns)')
            else:
                self._input_fault(fault, f'stamp {t_ns} ns, rate {[round(x, 6) for x in w]} rad/s')
        if jitter['stamp_jitter'] != n_jitter:   # flagged, the samples go on
            self._input_fault('stamp_jitter', f'{self.imu_path.jitter.describe()} (at {t_ns} ns)')
        for t, dt_ns, s_, w_, a_ in released:
            self._handle_fields(t, dt_ns, s_, w_, a_)

    def _handle_fields(self, t_ns: int, dt_ns: int, src, w, a) -> None:
        """One sample: ``src`` is the Imu message or its :class:`imu_wire.ImuView`; ``w``, ``a``
        its rates as floats; ``dt_ns`` its interval. Python floats per scalar (same IEEE products
        as numpy)."""
        self.n_in += 1
        dt = dt_ns * 1e-9
        dtheta = [[w[0] * dt, w[1] * dt, w[2] * dt]]
        dv = [[a[0] * dt, a[1] * dt, a[2] * dt]]
        if self._param_pending:
            for name in self._param_pending:
                self.param_from_ns[name] = t_ns
            self._param_pending.clear()
        self.events.before(self.proc)
        if self.feedback is not None:
            self._apply_feedback(t_ns)
        out = self.proc.process([t_ns], dtheta, dv)
        kinds = self.events.after(self.proc)
        if kinds:
            self._log_input_events(kinds, t_ns)
        self._n_since_spikes += 1
        if self._n_since_spikes >= 16:           # spike counts read every 16 samples (~1 us each)
            self._n_since_spikes = 0
            spikes = self.events.new_spikes(self.proc)
            if spikes:
                self._input_fault('spike', f'{spikes} discordant sample(s) at {t_ns} ns')
        if self.feedback is not None and 'time_jump' in kinds:
            self.feedback.on_reset(t_ns)                 # the reset forgot the external compensation
            self._publish_echo()
        # Intervals come from consecutive released stamps, accepted by the core or not (the
        # offline rule): ImuInputPath.push
        self.prev_t_ns = t_ns
        if out.t_ns.size:
            self.last_t_ns = t_ns
            self._publish_corrected(src, out.dtheta_b[0].tolist(), dt)
        for ev in out.drift_events:
            self._publish_drift(ev)

    def _log_input_events(self, kinds, t_ns) -> None:
        for kind in kinds:
            if kind == 'time_jump':
                self.log.event(kind, f'backwards time jump to {t_ns} ns: filters reset')
            elif kind == 'gap':
                self.log.event(kind, f'gap in the input before {t_ns} ns: window resynchronised')
            else:
                self.log.event(kind, f'rejected an input sample ({kind}) at stamp {t_ns} ns')

    def _publish_corrected(self, msg, dtheta_c, dt: float) -> None:
        rate = [dtheta_c[0] / dt, dtheta_c[1] / dt, dtheta_c[2] / dt]
        if not (math.isfinite(rate[0]) and math.isfinite(rate[1]) and math.isfinite(rate[2])):
            self.n_nonfinite_output += 1
            self.log.event('nonfinite_output', 'non-finite corrected sample withheld', level='error')
            return
        if isinstance(msg, imu_wire.ImuView):
            dt2 = dt ** 2
            self.pub_imu.publish(msg.with_gyro(rate, [v / dt2 for v in
                                                      self.proc.smoothing_variance().tolist()]))
            self.n_out += 1
            return
        out = Imu()
        out.header = msg.header
        out.orientation_covariance = msg.orientation_covariance
        out.orientation = msg.orientation
        out.angular_velocity.x, out.angular_velocity.y, out.angular_velocity.z = (float(v) for v in rate)
        out.linear_acceleration = msg.linear_acceleration
        out.linear_acceleration_covariance = msg.linear_acceleration_covariance
        var = self.proc.smoothing_variance() / dt ** 2
        cov = np.zeros(9)
        cov[[0, 4, 8]] = var
        out.angular_velocity_covariance = cov
        self.pub_imu.publish(out)
        self.n_out += 1

    def _publish_drift(self, ev) -> None:
        if np.all(np.isfinite(ev.drift_b)):
            self.pub_drift.publish(common.vector3_msg(ev.t_ns, ev.drift_b, frame_id=self.frame_id
                                                      or 'limu_link'))
            self.n_drift += 1

    def _publish_diagnostics(self) -> None:
        st = self.proc.status()
        rejected = sum(st['rejected'].values())
        level, message = 'OK', 'processing'
        if not st['attitude_known']:
            level, message = 'WARN', 'waiting for attitude (self-alignment): drift estimates held'
        elif any(not s <= self.proc.config.drift.invariant_max_sigma_rad_s
                 for s in st['invariant_sigma_rad_s']):
            held = ''.join(a for a, s in zip('xyz', st['invariant_sigma_rad_s'])
                           if not s <= self.proc.config.drift.invariant_max_sigma_rad_s)
            level, message = 'WARN', f'attitude too uncertain for the invariant of axes {held}: held'
        recent = self.log.recent()
        if recent:
            level, message = diagnostic_level(recent), diagnostic_message(recent)
        values = {
            'samples_in': self.n_in, 'samples_out': self.n_out, 'drift_epochs': self.n_drift,
            'rejected_total': rejected, 'nonfinite_output_withheld': self.n_nonfinite_output,
            'degree': st['degree'], 'residual_rms_rad': st['residual_rms_rad'],
            'discordant_samples': st['spikes'], 'drift_rad_s': st['drift_rad_s'],
            'drift_sigma_rad_s': st['drift_sigma_rad_s'], 'stationary': st['stationary'],
            'attitude_source': st['attitude_source'], 'attitude_in_use': st['attitude_in_use'],
            'attitude_sigma_deg': st['attitude_sigma_deg'], 'latitude_deg': st['latitude_deg'],
            'invariant_sigma_rad_s': st['invariant_sigma_rad_s'],
            'invariant_held_epochs': st['invariant_held_epochs'],
            'attitude_fixes_used': st['attitude_fixes_used'], 'attitude_messages': self.n_attitude_msgs,
            'smoothing_bypass': st['smoothing_bypass'],
            'resets': st['resets'], 'gaps': st['gaps'], 'malformed_messages': self.n_malformed,
            'oversized_messages': self.n_oversized,
            'K_omega': self.proc.config.drift.K_omega, 'compensation_rad_s': st['compensation_rad_s'],
            'imu_rate': self.rate_report or 'not measured yet',
            # readers matched to the output writer: what a test or an operator waits for before
            # feeding data (a reader not yet matched misses the samples published before it is)
            'output_subscribers': self.pub_imu.get_subscription_count(),
            # numbered, so that a reader can tell a lost diagnostic from a late one
            'diagnostics_seq': self.diag.n_published,
            'diagnostics_from_data_path': self.diag.n_from_data_path,
        }
        values.update({f'{k}_from_ns': v for k, v in self.param_from_ns.items()})
        if self.feedback is not None:
            fbk = self.feedback
            values.update({'feedback_seq': fbk.seq, 'feedback_t_from_ns': fbk.t_from_ns,
                           'feedback_applied_rad_s': fbk.applied_g.tolist(),
                           'feedback_requests': fbk.n_requests, 'feedback_applied': fbk.n_applied})
        values.update({f'rejected_{k}': v for k, v in st['rejected'].items()})
        values.update({f'attitude_fix_rejected_{k}': v for k, v in st['attitude_fixes_rejected'].items()})
        values.update({f'not_stationary_{k}': v for k, v in st['not_stationary_epochs'].items()})
        values.update({f'input_{k}': v for k, v in {**self.health.counts, **self.guard.counts,
                                                     **self.imu_path.jitter.counts}.items()})
        values.update({f'logged_{k}': v for k, v in self.log.counts.items()})
        status = common.diagnostic_status(f'{NODE_NAME}: gyro channels', level, message, values,
                                          hardware_id=self.get_namespace())
        self.pub_diag.publish(common.diagnostics_msg(self.last_t_ns, [status]))


def _quat(q):
    return (q.x, q.y, q.z, q.w)


def _sanitize(msg: Imu) -> None:
    """Replace a non-finite orientation and bad covariances by REP-145 'not provided'/'unknown'
    (the node forwards these fields; it must never publish NaN)."""
    if not all(map(math.isfinite, _quat(msg.orientation))):
        msg.orientation.x = msg.orientation.y = msg.orientation.z = 0.0
        msg.orientation.w = 1.0
        msg.orientation_covariance = common.NO_ORIENTATION_COV
    msg.orientation_covariance = sanitize_covariance(msg.orientation_covariance, unknown_first=-1.0)
    msg.angular_velocity_covariance = sanitize_covariance(msg.angular_velocity_covariance)
    msg.linear_acceleration_covariance = sanitize_covariance(msg.linear_acceleration_covariance)


def main(args: list[str] | None = None) -> int:
    """Console script ``primary_processing``."""
    return common.run_node(PrimaryProcessing, args, name=NODE_NAME)


if __name__ == '__main__':
    sys.exit(main())
