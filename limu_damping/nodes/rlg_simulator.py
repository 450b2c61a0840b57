"""``rlg_simulator`` node: publishes the simulated LIMU, GPS and truth on live topics.

Thin shell over :class:`limu_damping.core.sim.simulator.Simulator`. Parameters: ``SIMULATOR_SPECS``
(the physics, shared with ``limu-damping simulate``) plus ``NODE_SPECS`` (QoS, start-up), both in
:mod:`limu_damping.params.simulator`.
Defaults come from ``config/simulator.yaml``; ``--ros-args --params-file FILE`` and ``-p`` override.

Pacing: a timer ticks every ``publish_batch`` samples of simulated time divided by
``real_time_factor`` (10 ms at 1 kHz, clamped to [0.5 ms, 100 ms]); each tick publishes every sample
whose simulated stamp is due by the wall clock schedule ``t_sim = real_time_factor * (wall -
wall_0)``.
The schedule is absolute, so late ticks catch up and the rate does not drift; it starts when the
IMU topic has ``min_subscribers`` subscribers (and every subscriber the graph shows on an output topic
has matched): the primary subscribes only once its kernels are compiled, so nothing published is
lost to a node still starting. With ``real_time_factor = 0`` the node publishes bursts of
``min(qos_depth, 100) / 2`` IMU messages every 0.5 ms on a RELIABLE + KEEP_ALL writer: the
writer may never drop a sample that a reader has not acknowledged, so ``publish()`` blocks while
its history is full -- DDS' own flow control is the credit scheme, and the pace is that of the
slowest reader. End to end this is lossless only for readers with a KEEP_ALL history
(:func:`limu_damping.nodes.common.lossless_qos`): a KEEP_LAST reader acknowledges what DDS
delivered and may then overwrite it before its callback runs (measured: 28 850 of 30 000 samples
reached a KEEP_LAST(1000) Python subscriber, 30 000 of 30 000 a KEEP_ALL one, at ~3.3x real time).
"""
from __future__ import annotations

import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistWithCovarianceStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import HistoryPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, NavSatFix

from limu_damping.io.bag import truth_odometry_arrays
from limu_damping.nodes import common
from limu_damping.params.spec import ParameterError, ParamSpec, specs_with_yaml_defaults

NODE_NAME = 'rlg_simulator'
FOREVER_S = 7 * 86400.0           # duration_s = 0: a week of simulated time is "forever" here



def _simulator_params():
    """SIMULATOR_SPECS and simulator_config (imported late: the module belongs to the simulator core)."""
    from limu_damping.params import simulator as sim_params
    return sim_params.SIMULATOR_SPECS, sim_params.simulator_config


def node_specs() -> tuple[ParamSpec, ...]:
    """The node's whole table with the spec defaults: the simulator's (shared with ``limu-damping
    simulate``), then the node's own (QoS, start-up)."""
    from limu_damping.params import simulator as sim_params
    return tuple(sim_params.SIMULATOR_SPECS) + tuple(sim_params.NODE_SPECS)


class RlgSimulator(Node):
    """Publishes imu/raw (in its namespace, /limu by default) at the IMU rate and GPS/truth at
    their rates; see module doc."""

    def __init__(self, **node_kwargs) -> None:
        specs, simulator_config = _simulator_params()
        super().__init__(NODE_NAME, **common.in_default_namespace(node_kwargs))
        # config/simulator.yaml gives the defaults; --params-file / -p override them.
        self.params = common.NodeParams(self, specs_with_yaml_defaults(
            node_specs(), NODE_NAME, 'simulator.yaml', common.parameter_overrides(self)))
        p = self.params.values
        common.checked_topics(self, p, [s.name for s in specs if s.name.endswith('_topic')])
        sim_values = {s.name: p[s.name] for s in specs}
        forever = sim_values.get('duration_s', 0.0) == 0.0
        if forever:
            sim_values['duration_s'] = FOREVER_S
        from limu_damping.core.sim.simulator import Simulator
        try:
            self.sim = Simulator(simulator_config(sim_values))
        except ValueError as exc:   # cross-parameter checks of the core (e.g. rate ratios)
            raise ParameterError(str(exc)) from None
        self.done = Future()
        self.dt_ns = self.sim.dt_ns
        var_w, var_a = self.sim.imu_noise_variances()
        self._cov_w = np.diag(np.broadcast_to(var_w, (3,))).ravel()
        self._cov_a = np.diag(np.broadcast_to(var_a, (3,))).ravel()

        qos, low = common.stream_qos(p['qos_depth']), common.low_rate_qos(p['qos_depth'])
        self._lossless_stats = []
        if p['real_time_factor'] == 0.0:
            # KEEP_ALL + RELIABLE: the writer may not drop an unacknowledged sample, so publish()
            # blocks while the history is full -- DDS' own flow control is the credit scheme.
            qos = common.stream_qos(p['qos_depth'])
            qos.history = HistoryPolicy.KEEP_ALL
        self.pub_imu = self.create_publisher(Imu, p['imu_topic'], qos)
        self.pub_fix = self.create_publisher(NavSatFix, p['gps_fix_topic'], low)
        self.pub_vel = self.create_publisher(TwistWithCovarianceStamped, p['gps_vel_topic'], low)
        self.pub_odo = self.create_publisher(Odometry, p['truth_odometry_topic'], low)
        self.pub_drift = self.create_publisher(Vector3Stamped, p['truth_drift_topic'], low)
        self.pub_bias = self.create_publisher(Vector3Stamped, p['truth_accel_bias_topic'], low)
        self.pub_angle = self.create_publisher(Vector3Stamped, p['truth_angle_topic'], low)
        self.pub_clock = (self.create_publisher(Clock, '/clock', common.clock_qos())
                          if p['publish_clock'] else None)

        self._frame = p.get('frame_id', p.get('imu_frame_id', 'limu_link'))
        self._publish_truth = bool(p.get('publish_truth', True))
        self._rtf = p['real_time_factor']
        self.params.on_change = self._on_param_change
        self._chunk = None           # current SimChunk and read positions
        self._i_imu = self._i_truth = self._i_gps = 0
        self._prev_truth = (0, np.zeros(3))
        self._published = 0
        self._wall0 = None
        self._published_at_anchor = 0
        self._last_stamp = 0
        self._started = False            # min_subscribers reached (or waited wait_timeout_s)
        self._wait_since: float | None = None
        self._start_at = 0.0             # monotonic s: start_delay_s after the subscribers matched
        # The simulator *is* the time source: its timers run on the steady clock even when a
        # launch file sets use_sim_time for every node (on sim time they would wait for the
        # /clock that only they publish).
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self._timer = self.create_timer(self._tick_period(), self._tick, clock=steady)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', low)
        self._diag_timer = self.create_timer(1.0, self._diagnostics, clock=steady)   # 1 Hz wall
        outs = [self.pub_imu, self.pub_fix, self.pub_vel]
        if self._publish_truth:
            outs += [self.pub_odo, self.pub_drift, self.pub_bias, self.pub_angle]
        self.get_logger().info(
            f"scenario {p.get('scenario', '?')}, {self.sim.imu_rate_hz:g} Hz, duration "
            f"{'forever' if forever else f'{self.sim.duration_s:g} s'}, real_time_factor "
            f"{self._rtf:g}; publishing {', '.join(pub.topic_name for pub in outs)}")

    # -- publishing loop --------------------------------------------------------------------------
    def _tick_period(self) -> float:
        if self._rtf == 0.0:
            return 0.0005          # lossless mode: DDS flow control sets the pace
        period = self.params['publish_batch'] / self.sim.imu_rate_hz / self._rtf
        return min(0.1, max(0.0005, period))

    def _on_param_change(self, name, value) -> None:
        if name == 'real_time_factor':
            # Re-anchor the wall schedule at the current simulated time: no jump, no burst.
            self._rtf = float(value)
            self._wall0 = None
            self._published_at_anchor = self._published
            self._timer.timer_period_ns = int(self._tick_period() * 1e9)
            self._timer.reset()

    def _subscribers_ready(self) -> bool:
        """``min_subscribers`` on the IMU topic and every subscriber the graph shows on an output
        topic matched (a GPS reader of the secondary matched late would miss the first fixes);
        True for good once it was, or after ``wait_timeout_s`` (with a warning)."""
        if self._started:
            return time.monotonic() >= self._start_at
        p = self.params.values
        pubs = [self.pub_imu, self.pub_fix, self.pub_vel]
        if (self.pub_imu.get_subscription_count() >= p['min_subscribers']
                and all(pub.get_subscription_count() >= self.count_subscribers(pub.topic_name)
                        for pub in pubs)):
            self._started = True
            if p['min_subscribers'] > 0:
                self._start_at = time.monotonic() + p['start_delay_s']
                self.get_logger().info(f'{self.pub_imu.get_subscription_count()} subscriber(s) on '
                                       f'{self.pub_imu.topic_name}: publishing')
            return time.monotonic() >= self._start_at
        now = time.monotonic()
        if self._wait_since is None:
            self._wait_since = now
            self.get_logger().info(
                f"waiting for {p['min_subscribers']} subscriber(s) on {self.pub_imu.topic_name} "
                '(min_subscribers; 0 = do not wait)')
        if p['wait_timeout_s'] > 0.0 and now - self._wait_since >= p['wait_timeout_s']:
            self.get_logger().warning(
                f"{p['wait_timeout_s']:g} s without {p['min_subscribers']} subscriber(s) on "
                f'{self.pub_imu.topic_name}; publishing anyway')
            self._started = True
        return self._started

    def _tick(self) -> None:
        if self.done.done() or not self._subscribers_ready():
            return
        if self._rtf == 0.0:
            self._tick_lossless()
            return
        now = time.monotonic()
        if self._wall0 is None:
            self._wall0 = now
            self._published_at_anchor = self._published
        due_ns = int((now - self._wall0) * self._rtf * 1e9)
        # Cap one tick at 0.2 s of simulated data so a stalled process catches up in steps.
        max_n = max(1, int(0.2 * self.sim.imu_rate_hz))
        n_due = min(self._published_at_anchor + due_ns // self.dt_ns - self._published, max_n)
        if n_due > 0:
            self._publish(n_due)

    def _tick_lossless(self) -> None:
        burst = max(1, min(self.params['qos_depth'], 100) // 2)
        t0 = time.monotonic()
        self._publish(burst)
        self._lossless_stats.append(time.monotonic() - t0)

    def _publish(self, n: int) -> None:
        while n > 0:
            if self._chunk is None or self._i_imu >= self._chunk.imu.t_ns.shape[0]:
                self._chunk = self.sim.next_chunk(max(1, int(self.sim.imu_rate_hz)))
                self._i_imu = self._i_truth = self._i_gps = 0
                if self._chunk is None:
                    self._finish()
                    return
            imu = self._chunk.imu
            j = min(imu.t_ns.shape[0], self._i_imu + n)
            dt = self.sim.dt
            for k in range(self._i_imu, j):
                self.pub_imu.publish(common.imu_msg(
                    int(imu.t_ns[k]), imu.dtheta_b[k] / dt, imu.dv_b[k] / dt,
                    frame_id=self._frame, angular_velocity_covariance=self._cov_w,
                    linear_acceleration_covariance=self._cov_a))
            n -= j - self._i_imu
            self._published += j - self._i_imu
            self._i_imu = j
            self._last_stamp = int(imu.t_ns[j - 1])
            self._publish_low_rate(self._last_stamp)
        if self.pub_clock is not None:
            self.pub_clock.publish(Clock(clock=common.time_from_ns(self._last_stamp)))

    def _publish_low_rate(self, up_to_ns: int) -> None:
        p = self.params.values
        tr, gps = self._chunk.truth, self._chunk.gps
        i0, i1 = self._i_truth, int(np.searchsorted(tr.t_ns, up_to_ns, side='right'))
        if i1 > i0 and self._publish_truth:
            sl = slice(i0, i1)
            sub = type(tr)(**{f: getattr(tr, f)[sl] for f in tr.__dataclass_fields__})
            odo = truth_odometry_arrays(sub, self.sim.lla0, *self._prev_truth)
            self._prev_truth = (int(sub.t_ns[-1]), sub.angle_b[-1].copy())
            for k in range(i1 - i0):
                t = int(sub.t_ns[k])
                self.pub_odo.publish(common.odometry_msg(
                    t, odo['pos_n'][k], odo['quat_nb'][k], odo['vel_b'][k], odo['omega_b'][k],
                    frame_id=p['world_frame_id'], child_frame_id=self._frame))
                f = self._frame
                self.pub_drift.publish(common.vector3_msg(t, sub.gyro_drift_b[k], frame_id=f))
                self.pub_bias.publish(common.vector3_msg(t, sub.accel_bias_b[k], frame_id=f))
                self.pub_angle.publish(common.vector3_msg(t, sub.angle_b[k], frame_id=f))
        self._i_truth = i1
        g0, g1 = self._i_gps, int(np.searchsorted(gps.t_ns, up_to_ns, side='right'))
        for k in range(g0, g1):
            t = int(gps.t_ns[k])
            self.pub_fix.publish(common.navsatfix_msg(t, gps.lla[k], gps.sigma_pos_enu[k],
                                                      int(gps.status[k]),
                                                      frame_id=p['gps_frame_id']))
            self.pub_vel.publish(common.twist_cov_msg(t, gps.vel_n[k], gps.sigma_vel[k],
                                                      frame_id=p['world_frame_id']))
        self._i_gps = g1

    def _diagnostics(self) -> None:
        """Pacing health: how far the published simulated time lags the wall schedule."""
        lag_s = 0.0
        if self._wall0 is not None and self._rtf > 0:
            due = (self._published_at_anchor * self.dt_ns * 1e-9
                   + (time.monotonic() - self._wall0) * self._rtf)
            lag_s = max(0.0, due - self._published * self.dt_ns * 1e-9)
        level = 'OK' if lag_s < 0.05 else 'WARN'
        st = common.diagnostic_status(
            f'{self.get_name()}: pacing', level,
            'on schedule' if level == 'OK' else f'{lag_s:.3f} s behind schedule',
            {'imu_published': self._published, 'sim_time_s': self._last_stamp * 1e-9,
             'real_time_factor': self._rtf, 'lag_s': lag_s,
             'imu_subscribers': self.pub_imu.get_subscription_count()},
            hardware_id=self.get_namespace())
        self.pub_diag.publish(common.diagnostics_msg(self._last_stamp, [st]))

    def _finish(self) -> None:
        if not self.done.done():
            extra = ''
            if self._lossless_stats:
                extra = f', slowest burst {max(self._lossless_stats) * 1e3:.1f} ms'
            self.get_logger().info(f'finished: {self._published} IMU samples published{extra}')
            # Give reliable subscribers a moment to receive the tail before the process exits.
            self.pub_imu.wait_for_all_acked(Duration(seconds=2.0))
            self.done.set_result(0)


def main(args: list[str] | None = None) -> int:
    """Console script ``rlg_simulator``."""
    return common.run_node(RlgSimulator, args, name=NODE_NAME)


if __name__ == '__main__':
    sys.exit(main())
