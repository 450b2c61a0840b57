"""``secondary_processing`` node: SINS/GPS robust error-state filter with closed-loop damping.

Thin shell over :class:`limu_damping.core.secondary.processor.SecondaryProcessor` (the object ``limu-damping
process`` runs over bags). Inputs: the corrected Imu, /gps/fix, /gps/vel. Outputs at ``output_rate_hz``:
/limu/nav/odometry (pose in the local ENU frame about the first solution, twist in the body frame,
REP-105), /limu/nav/fix, the sensor-error estimates and /diagnostics. Parameters: ``SECONDARY_SPECS``
with defaults from ``config/secondary.yaml``.
"""
from __future__ import annotations

import math
import sys
import time
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistWithCovarianceStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Imu, NavSatFix

from limu_damping.core.common.burst_log import BurstLog
from limu_damping.core.common.earth import lla_to_enu
from limu_damping.core.input.health import FAULT_TEXT, GpsInputCheck, diagnostic_level, diagnostic_message
from limu_damping.core.input.path import ImuInputPath
from limu_damping.core.stages import GpsEvents, GpsInput, SecondaryImuEvents
from limu_damping.io.cdr import imu_wire
from limu_damping.nodes import common
from limu_damping.params import input_health as health_params
from limu_damping.params import secondary as secondary_params
from limu_damping.params.lifetime import LIFETIME_SPECS
from limu_damping.params.profiles import SENSOR_PROFILE_SPEC
from limu_damping.params.spec import select_values, specs_with_yaml_defaults

NODE_NAME = 'secondary_processing'
#: Depth of the IMU subscription: 10 s at 1 kHz (an overrun KEEP_LAST history loses and reorders).
IMU_QUEUE_DEPTH = 10000


def node_specs() -> list:
    """The node's whole table with the spec defaults: the secondary level's and the IMU and GPS
    input checks."""
    return ([SENSOR_PROFILE_SPEC] + list(secondary_params.SECONDARY_SPECS)
            + list(health_params.IMU_HEALTH_SPECS)
            + list(health_params.GPS_HEALTH_SPECS) + list(LIFETIME_SPECS))


class SecondaryProcessing(Node):
    """Fuses the corrected IMU with GPS; publishes navigation, sensor errors and diagnostics.

    Over the size guide on purpose: the class is only wiring (parameters, three subscriptions and
    five publishers, the feedback link, the TF broadcaster), but its diagnostics are a flat key/value
    list with one line per counter that the tests, the report and an operator read; the processing
    is in the core (:mod:`limu_damping.core.stages`,
    :class:`~limu_damping.core.secondary.processor.SecondaryProcessor`).
    """

    def __init__(self, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **common.in_default_namespace(node_kwargs))
        specs = specs_with_yaml_defaults(node_specs(), NODE_NAME, 'secondary.yaml',
                                         common.parameter_overrides(self))
        self.params = common.NodeParams(self, specs, on_change=self._on_param_change)
        self.param_from_ns: dict[str, int] = {}  # name -> newest IMU stamp received at the change
        p = self.params.values
        common.checked_topics(self, p, [s.name for s in secondary_params.SECONDARY_SPECS
                                        if s.name.endswith('_topic')])
        # Imported once the parameters are resolved: a start-up refused for a bad parameter or
        # parameter file exits before scipy.spatial loads (~1 s of CPU, far more on a busy machine).
        from scipy.spatial.transform import Rotation

        from limu_damping.core.secondary.processor import SecondaryProcessor
        self._rotation = Rotation
        self.proc = SecondaryProcessor(secondary_params.secondary_config(
            select_values(secondary_params.SECONDARY_SPECS, p)))
        self.nominal_dt_ns = int(round(1e9 / p['nominal_imu_rate_hz']))
        self.gap_ns = int(round(p['max_gap_s'] * 1e9))
        self.prev_t_ns: int | None = None
        self.last_omega_b = np.zeros(3)
        # (stamp, rate) of the samples received but not yet output (the core runs imu_lag_s behind):
        # the odometry twist carries the rate of the sample at its own stamp, as `process` writes it.
        self._omega_hist: deque = deque(
            maxlen=int((p['imu_lag_s'] + 2.0) * 1e9 / self.nominal_dt_ns) + 16)
        self.origin_lla: np.ndarray | None = None
        self.n_imu = self.n_fix = self.n_vel = self.n_out = 0
        self.n_gps_rejected_input = 0
        self._imu_wall: float | None = None     # monotonic time of the last IMU message
        self.first_t_ns: int | None = None      # stamp of the first IMU sample processed
        self.log = BurstLog(self.get_logger())
        # input checks the core does not make: limu_damping/core/input/health.py
        # (the same path limu-damping process runs over a bag: limu_damping/core/input/path.py)
        hcfg = health_params.to_core(p, 1.0 / p['nominal_imu_rate_hz'], 1.0)    # p has imu_lag_s
        self.imu_path = ImuInputPath(hcfg, self.nominal_dt_ns, self.gap_ns)
        self.health, self.guard = self.imu_path.health, self.imu_path.guard
        self.gps_check = GpsInputCheck(hcfg)
        self.gps_input = GpsInput(self.gps_check)       # check, then into the processor
        self.n_malformed = 0
        self.n_oversized = 0
        self._frame_ok_raw = None
        self._fields_ok_raw = None
        self.gps_events = GpsEvents()              # late/stale GPS, rejections, once per epoch
        self.imu_events = SecondaryImuEvents()
        qos = common.stream_qos(IMU_QUEUE_DEPTH)
        low = common.low_rate_qos()
        self.pub_odom = self.create_publisher(Odometry, p['odometry_topic'], low)
        self.pub_fix = self.create_publisher(NavSatFix, p['fix_topic'], low)
        self.pub_bg = self.create_publisher(Vector3Stamped, p['gyro_bias_topic'], low)
        self.pub_ba = self.create_publisher(Vector3Stamped, p['accel_bias_topic'], low)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', low)
        # raw: the 1 kHz input read straight from the CDR bytes (io/cdr/imu_wire.py): no rclpy message
        # objects per sample (~54 us each); same numbers as _on_imu
        imu_sub = self.create_subscription(Imu, p['imu_topic'], self._on_imu_raw, qos, raw=True)
        fix_sub = self.create_subscription(NavSatFix, p['gps_fix_topic'], self._on_fix, low)
        vel_sub = self.create_subscription(TwistWithCovarianceStamped, p['gps_vel_topic'],
                                           self._on_vel, low)
        self.diag = common.DiagnosticsSchedule(1.0, self._publish_diagnostics)
        self.create_timer(1.0, self.diag.publish)
        if p['end_with_input_s'] > 0.0:
            self.done = common.EndWithInput(self, imu_sub.topic_name, p['end_with_input_s'],
                                            lambda: self.n_imu).done
        self.pub_request = None
        if p['coupling'] == 'tight':
            self._start_feedback(p)
        self.tf = None
        if p['publish_tf']:
            self._make_tf_broadcaster()
        self.get_logger().info(f'secondary processing {imu_sub.topic_name} + {fix_sub.topic_name} '
                               f'+ {vel_sub.topic_name} -> {self.pub_odom.topic_name}, '
                               f'{self.pub_fix.topic_name}: '
                               f"damping {p['damping_mode']}, robust {p['robust_kind']}, "
                               f"coupling {p['coupling']}, alignment {p['alignment']}")

    def destroy_node(self) -> None:
        # the run's counts in the log: a launch (or its test) sees what went through
        self.get_logger().info(f'secondary processing: IMU in {self.n_imu}, fixes {self.n_fix}, '
                               f'velocities {self.n_vel}, navigation out {self.n_out}')
        super().destroy_node()

    def _on_param_change(self, name, value) -> None:
        # Validated by NodeParams (only read_only=False specs reach here); runs in the executor
        # between two message callbacks, so the next filter epoch is the first with the new value.
        if name == 'damping_mode':
            self.proc.set_damping_mode(value)
        self.param_from_ns[name] = self.prev_t_ns or 0
        self.get_logger().info(f'parameter {name} set to {value}')

    # -- tight coupling (limu_damping/nodes/feedback.py) ---------------------------------------------
    def _start_feedback(self, p) -> None:
        import os
        import time

        from diagnostic_msgs.msg import DiagnosticStatus

        from limu_damping.nodes import feedback
        self._fb_mod = feedback
        # one session per node run: a restarted secondary (seq from 1) is obeyed by the primary
        self.session = f'{os.getpid()}-{time.time_ns()}'
        self.n_requests = self.n_echoes = 0
        qos = feedback.feedback_qos()
        self.pub_request = self.create_publisher(DiagnosticStatus, p['feedback_topic'], qos)
        sub = self.create_subscription(DiagnosticStatus, p['feedback_echo_topic'], self._on_echo,
                                       qos)
        self.get_logger().info(f'tight coupling: requests {self.pub_request.topic_name}, echo '
                               f'{sub.topic_name}')

    def _on_echo(self, msg) -> None:
        self._guard(self._handle_echo, msg)

    def _handle_echo(self, msg) -> None:
        try:
            echo = self._fb_mod.decode_echo(msg)
        except ValueError as exc:
            self.log.event('feedback_bad_echo', f'feedback echo ignored: {exc}')
            return
        self.n_echoes += 1
        self.proc.add_echo(echo, self.session)
        self._publish_outputs()

    def _maybe_request(self) -> None:
        req = self.proc.feedback_request()
        if req is not None:
            self.pub_request.publish(self._fb_mod.encode_request(req, self.session))
            self.n_requests += 1

    def _make_tf_broadcaster(self) -> None:
        try:
            from tf2_ros import TransformBroadcaster
            self.tf = TransformBroadcaster(self)
        except ImportError:
            self.get_logger().warn('publish_tf is set but tf2_ros is not installed: no /tf')

    # -- inputs -----------------------------------------------------------------------------------
    def _guard(self, fn, msg) -> None:
        try:
            fn(msg)
        except Exception as exc:  # noqa: BLE001 - a message must never take the node down
            self.log.event('internal_error', f'message dropped after an internal error: {exc!r}',
                           level='error')

    def _on_imu(self, msg: Imu) -> None:
        self.diag.poll()
        self._guard(self._handle_imu, msg)

    def _on_imu_raw(self, data: bytes) -> None:
        try:
            self.diag.poll()
            view, msg, fault, detail = imu_wire.decode(data)
            if view is None:
                if msg is not None:            # not the little-endian layout: decoded by rclpy
                    self._handle_imu(msg)
                else:
                    self.n_oversized += fault == 'oversized_message'
                    self.n_malformed += fault == 'malformed_message'
                    self._input_fault(fault, detail)
                return
            if self._wire_fields_ok(view):
                self._imu_sample(view.t_ns, view.gyro, view.accel)
        except Exception as exc:  # noqa: BLE001 - a message must never take the node down
            self.log.event('internal_error', f'message dropped after an internal error: {exc!r}',
                           level='error')

    def _on_fix(self, msg: NavSatFix) -> None:
        self._guard(self._handle_fix, msg)

    def _on_vel(self, msg: TwistWithCovarianceStamped) -> None:
        self._guard(self._handle_vel, msg)

    def _handle_imu(self, msg: Imu) -> None:
        o = msg.orientation
        ok, kinds = self.health.check_fields(msg.header.frame_id, [o.x, o.y, o.z, o.w],
                                             msg.orientation_covariance,
                                             msg.angular_velocity_covariance,
                                             msg.linear_acceleration_covariance)
        for k in kinds:
            self._input_fault(k, f'IMU stamp {common.ns_from_time(msg.header.stamp)} ns')
        if not ok:
            return
        w, a = msg.angular_velocity, msg.linear_acceleration
        self._imu_sample(common.ns_from_time(msg.header.stamp), (w.x, w.y, w.z), (a.x, a.y, a.z))

    # -- input checks (limu_damping/core/input/health.py) -----------------------------------------
    def _input_fault(self, kind: str, detail: str) -> None:
        self.log.event(kind, f'{FAULT_TEXT.get(kind, kind)} ({kind}): {detail}',
                       level='error' if diagnostic_level([kind]) == 'ERROR' else 'warn')

    def _wire_fields_ok(self, view) -> bool:
        """frame_id (rejected if unexpected) and covariances/orientation (flagged: the secondary does
        not forward them). Cheap on good input: one compare, one unpack and a sum."""
        if view.frame_id_raw != self._frame_ok_raw:
            fid = view.frame_id_raw.decode('utf-8', 'replace')
            ok, kinds = self.health.check_fields(fid)
            for k in kinds:
                self._input_fault(k, f'IMU frame_id {fid[:40]!r} at stamp {view.t_ns} ns')
            if not ok:
                return False
            self._frame_ok_raw = view.frame_id_raw
        key = view.checked_fields_key()
        if key == self._fields_ok_raw:            # the same fields as the last good message
            return True
        v = view.doubles()
        if view.fields_plainly_valid(v):
            self._fields_ok_raw = key
            return True
        _, kinds = self.health.check_fields(self.health.frame_id, *view.checked_fields(v))
        for k in kinds:
            self._input_fault(k, f'IMU stamp {view.t_ns} ns')
        return True

    def _imu_sample(self, t_ns: int, omega, a) -> None:
        """Saturated/stuck axis (rejected), the stamp guard and the interval rule
        (:meth:`ImuInputPath.push`), then :meth:`_imu_process`."""
        jitter = self.imu_path.jitter.counts
        n_jitter = jitter['stamp_jitter']
        fault, released = self.imu_path.push(t_ns, omega, a)
        if fault:
            self.n_imu += 1                        # treated as lost (the core sees a gap)
            if fault == 'stamp_outlier':
                self._input_fault(fault, 'IMU stamp(s) inconsistent with the timeline dropped '
                                         f'(at {t_ns} ns)')
            else:
                self._input_fault(fault, f'IMU stamp {t_ns} ns')
        if jitter['stamp_jitter'] != n_jitter:     # flagged, the samples go on
            self._input_fault('stamp_jitter', f'{self.imu_path.jitter.describe()} (at {t_ns} ns)')
        for t, dt_ns, _, w_, a_ in released:
            self._imu_process(t, dt_ns, w_, a_)

    def _check_gps_events(self, t_ns: int) -> None:
        """Outage start, and (once per filter epoch) late/stale GPS and robust rejections."""
        for k in self.gps_check.on_imu(t_ns):
            self._input_fault(k, f'no valid GPS fix for {self.gps_check.outage_s(t_ns):.1f} s')
        for kind, new, total in self.gps_events.poll(self.proc):
            self._input_fault(kind, f'{new} at IMU time {t_ns} ns (total {total})')

    def imu_span_s(self) -> float | None:
        """Seconds of IMU data processed (first to last stamp; None before the first)."""
        if self.first_t_ns is None or self.prev_t_ns is None:
            return None
        return (self.prev_t_ns - self.first_t_ns) * 1e-9

    def _imu_process(self, t_ns: int, dt_ns: int, omega, a) -> None:
        """One IMU sample: rates ``omega`` (rad/s), ``a`` (m/s^2) as 3 floats each, its interval
        ``dt_ns``. Python floats per scalar (the same IEEE products as numpy, cheaper per call)."""
        self.n_imu += 1
        self._imu_wall = time.monotonic()
        dt = dt_ns * 1e-9
        if self.first_t_ns is None:
            self.first_t_ns = t_ns
        self.prev_t_ns = t_ns
        self.imu_events.before(self.proc)
        self.proc.add_imu([t_ns], [[omega[0] * dt, omega[1] * dt, omega[2] * dt]],
                          [[a[0] * dt, a[1] * dt, a[2] * dt]])
        for key in self.imu_events.after(self.proc):
            self.log.event(key, f'IMU input event {key} at stamp {t_ns} ns')
        if math.isfinite(omega[0]) and math.isfinite(omega[1]) and math.isfinite(omega[2]):
            self.last_omega_b = omega
            if self._omega_hist and t_ns < self._omega_hist[-1][0]:
                self._omega_hist.clear()              # backwards jump: the old pass is gone
            self._omega_hist.append((t_ns, omega))
        self._check_gps_events(t_ns)
        if self.pub_request is not None:
            self._maybe_request()
        self._publish_outputs()

    def _handle_fix(self, msg: NavSatFix) -> None:
        self.n_fix += 1
        t_ns, lla, cov, status = common.navsatfix_to_arrays(msg)
        ok, kinds = self.gps_input.fix(self.proc, t_ns, lla, np.diagonal(cov), status,
                                       msg.header.frame_id, newest_imu_ns=self.prev_t_ns)
        for k in kinds:
            self._input_fault(k, f'GPS fix at {t_ns} ns (status {status})')
        if not ok:
            self.n_gps_rejected_input += 1

    def _handle_vel(self, msg: TwistWithCovarianceStamped) -> None:
        self.n_vel += 1
        t_ns, vel, cov = common.twist_cov_to_arrays(msg)
        ok, kinds = self.gps_input.vel(self.proc, t_ns, vel, np.diagonal(cov)[:3], msg.header.frame_id,
                                       newest_imu_ns=self.prev_t_ns)
        for k in kinds:
            self._input_fault(k, f'GPS velocity at {t_ns} ns')
        if not ok:
            self.n_gps_rejected_input += 1

    # -- outputs ------------------------------------------------------------------------------------
    def _publish_outputs(self) -> None:
        out = self.proc.outputs()
        p = self.params.values
        for k in range(out.t_ns.size):
            lla, vel_n, q, sig = out.lla[k], out.vel_n[k], out.quat_nb[k], out.sigma[k]
            if not (np.all(np.isfinite(lla)) and np.all(np.isfinite(vel_n)) and np.all(np.isfinite(q))):
                self.log.event('nonfinite_output', 'non-finite navigation solution withheld', 'error')
                continue
            if self.origin_lla is None:
                self.origin_lla = lla.copy()
            t = int(out.t_ns[k])
            pos_n = lla_to_enu(lla, self.origin_lla)
            C_bn = self._rotation.from_quat(q).inv()
            vel_b = C_bn.apply(vel_n)
            sig = np.where(np.isfinite(sig), sig, 0.0)
            pose_cov = np.zeros((6, 6))
            pose_cov[:3, :3] = np.diag(sig[0:3] ** 2)
            pose_cov[3:, 3:] = np.diag(sig[6:9] ** 2)
            R = C_bn.as_matrix()
            twist_cov = np.zeros((6, 6))
            twist_cov[:3, :3] = R @ np.diag(sig[3:6] ** 2) @ R.T
            twist_cov[3:, 3:] = np.eye(3) * (1e-6) ** 2
            self.pub_odom.publish(common.odometry_msg(
                t, pos_n, q, vel_b, self._omega_at(t), frame_id=p['world_frame_id'],
                child_frame_id=p['body_frame_id'], pose_covariance=pose_cov,
                twist_covariance=twist_cov))
            self.pub_fix.publish(common.navsatfix_msg(t, lla, sig[0:3], frame_id=p['body_frame_id']))
            self.pub_bg.publish(common.vector3_msg(t, out.gyro_bias_b[k], frame_id=p['body_frame_id']))
            self.pub_ba.publish(common.vector3_msg(t, out.accel_bias_b[k], frame_id=p['body_frame_id']))
            if self.tf is not None:
                self._broadcast_tf(t, pos_n, q)
            self.n_out += 1

    def _omega_at(self, t_ns: int) -> np.ndarray:
        """Rate of the first received sample with stamp >= ``t_ns`` (else the newest one)."""
        h = self._omega_hist
        while len(h) > 1 and h[0][0] < t_ns:
            h.popleft()
        return h[0][1] if h else self.last_omega_b

    def _broadcast_tf(self, t_ns, pos_n, q) -> None:
        from geometry_msgs.msg import TransformStamped
        tr = TransformStamped()
        tr.header.stamp = common.time_from_ns(t_ns)
        tr.header.frame_id = self.params['world_frame_id']
        tr.child_frame_id = self.params['body_frame_id']
        tr.transform.translation.x, tr.transform.translation.y, tr.transform.translation.z = (
            float(v) for v in pos_n)
        r = tr.transform.rotation
        r.x, r.y, r.z, r.w = (float(v) for v in q)
        self.tf.sendTransform(tr)

    def _publish_diagnostics(self) -> None:
        d = self.proc.diagnostics()
        state = d['alignment'].get('state', '')
        level, message = 'OK', f"navigating ({d['mode']}, {d['coupling']})"
        align = d['alignment']
        if state in ('aligning',):
            # a fixed text per kind (the report groups statuses by message); numbers in the values
            how = ('in motion: GPS velocity integration'
                   if align.get('kind') == 'in_motion' or align.get('moving')
                   else 'stationary levelling + gyrocompassing')
            again = 're-' if align.get('reason') == 'imu_gap' else ''
            level, message = 'WARN', f'{again}aligning ({how})'
            if str(align.get('reason', '')).startswith('divergence'):
                level, message = 'ERROR', f'navigation diverged, aligning again ({how})'
        recent = self.log.recent()
        if recent:
            level, message = diagnostic_level(recent), diagnostic_message(recent)
        elif self.gps_check.in_outage and state not in ('aligning',):
            level, message = 'WARN', 'input faults: gps_outage'
        # no IMU for a while (e.g. the primary died): nothing is integrated or published meanwhile
        silent_s = 0.0 if self._imu_wall is None else time.monotonic() - self._imu_wall
        if silent_s > 1.0:
            level, message = 'WARN', 'input faults: imu_silent'     # seconds in imu_silent_s
        values = {'imu_in': self.n_imu, 'gps_fix_in': self.n_fix, 'gps_vel_in': self.n_vel,
                  'outputs': self.n_out, 'gps_invalid_input': self.n_gps_rejected_input,
                  'mode': d['mode'], 'lambda': d['lambda'], 'alignment': state,
                  'malformed_messages': self.n_malformed, 'gaps_widened': self.proc.counts['gaps_widened'],
                  'oversized_messages': self.n_oversized,
                  'gps_outage_s': self.gps_check.outage_s(self.prev_t_ns or 0),
                  'imu_silent_s': round(silent_s, 3),
                  # readers matched to the output writers (the ready handshake of a consumer)
                  'odometry_subscribers': self.pub_odom.get_subscription_count(),
                  'fix_subscribers': self.pub_fix.get_subscription_count()}
        values.update({f'input_{k}': v for k, v in {**self.health.counts, **self.guard.counts,
                                                     **self.imu_path.jitter.counts,
                                                     **self.gps_check.counts}.items()})
        values.update({f'logged_{k}': v for k, v in self.log.counts.items()})
        values.update({f'count_{k}': v for k, v in d['counts'].items()})
        # the alignment's kind, method, window, sigmas, residual (SecondaryProcessor.alignment)
        for k, v in align.items():
            if k == 'state':
                continue
            for kk, vv in (v.items() if isinstance(v, dict) else [('', v)]):
                values[f"alignment_{k}{'_' + kk if kk else ''}"] = (
                    'nan' if isinstance(vv, float) and math.isnan(vv) else vv)
        values.update({f'{k}_from_ns': v for k, v in self.param_from_ns.items()})
        if self.pub_request is not None:
            values.update({'feedback_requests_sent': self.n_requests,
                           'feedback_echoes_received': self.n_echoes})
        values.update({f'filter_{k}': v for k, v in d.get('filter_counts', {}).items()})
        for key in ('mean_nis_pos', 'mean_nis_vel', 'nis_per_dof', 'sigma_pos_m', 'gyro_bias_b',
                    'accel_bias_b'):
            if key in d:
                v = d[key]
                values[key] = v if not (isinstance(v, float) and math.isnan(v)) else 'nan'
        # the online GPS noise estimate and the adaptive Lambda's counters (docs/algorithms.md)
        for group in ('gps_noise', 'adaptive'):
            for k, v in d.get(group, {}).items():
                values[f'{group}_{k}'] = 'nan' if isinstance(v, float) and math.isnan(v) else v
        status = common.diagnostic_status(f'{NODE_NAME}: navigation', level, message, values,
                                          hardware_id=self.get_namespace())
        self.pub_diag.publish(common.diagnostics_msg(self.prev_t_ns or 0, [status]))


def main(args: list[str] | None = None) -> int:
    """Console script ``secondary_processing``."""
    return common.run_node(SecondaryProcessing, args, name=NODE_NAME)


if __name__ == '__main__':
    sys.exit(main())
