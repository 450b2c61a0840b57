"""The ROS shell shared by every node: parameters from ParamSpec tables, QoS, message helpers, main.

Nodes stay thin: they declare their parameter table with :class:`NodeParams`, convert messages with
the ``*_msg`` / ``*_to_arrays`` helpers below (numpy in, numpy out, SI units, int64 ns stamps) and
start through :func:`run_node`, which spins an ``EventsExecutor`` (one 1 kHz Imu hop costs ~27 % of
a core with it here vs ~55 % with the SingleThreadedExecutor), shuts down cleanly on SIGINT/SIGTERM
and turns a bad parameter into one line on stderr and a non-zero exit.
"""
from __future__ import annotations

import contextlib
import math
import os
import re
import signal
import sys
import tempfile
import time
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import TwistWithCovarianceStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, NavSatFix, NavSatStatus

from limu_damping.params.files import check_sections_for_node, params_files_in_args, read_params_file
from limu_damping.params.spec import ParameterError, ParamSpec, spec_table
from limu_damping.params.topics import DEFAULT_NAMESPACE

_NS = 1_000_000_000
# Parameters every rclpy node has, or that ROS tooling sets, which are not in our tables.
_ROS_OWN_PARAMS = ('use_sim_time', 'start_type_description_service')
# The parameter files of this process's command line (read by run_node), checked by NodeParams
# against the node's fully qualified name.
_COMMAND_LINE_PARAMS_FILES: list = []

# ------------------------------------------------------------------------------------ parameters

_ROS_TYPE = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
             float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
             list: ParameterType.PARAMETER_DOUBLE_ARRAY}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """ROS ParameterDescriptor for one spec: description with the allowed range, range, read_only.

    ROS ranges are closed and need both ends; an open or one-sided bound is stated in
    ``additional_constraints`` only (and enforced by :class:`NodeParams`), so that ``ros2 param
    describe`` never shows the largest double as a bound.
    """
    text = spec.description.rstrip()
    d = ParameterDescriptor(name=spec.name, type=_ROS_TYPE[spec.kind],
                            description=(f"{text}{'' if text.endswith('.') else '.'} "
                                         f'Allowed: {spec.range_text()}.'),
                            read_only=spec.read_only,
                            # the type is the spec's: NodeParams turns an integer given for a double
                            # into a double before ROS sees it (YAML and -p write 60 for 60.0), and a
                            # wrong type reaches NodeParams' check, whose message names the parameter
                            dynamic_typing=True)
    if spec.choices is not None or spec.low is not None or spec.high is not None:
        d.additional_constraints = spec.range_text()
    two_sided = (spec.low is not None and spec.high is not None
                 and not (spec.low_open or spec.high_open))
    if two_sided and spec.kind is int:
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=0)]
    elif two_sided and spec.kind is float:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                     to_value=float(spec.high), step=0.0)]
    return d


def _as_spec_type(spec: ParamSpec, param: Parameter) -> Parameter:
    """``param`` with an integer (array) value as the double (array) a float spec declares; other
    values unchanged (validation is NodeParams' job)."""
    value = param.value
    if spec.kind is float and param.type_ == Parameter.Type.INTEGER:
        return Parameter(param.name, Parameter.Type.DOUBLE, float(value))
    if spec.kind is list and param.type_ == Parameter.Type.INTEGER_ARRAY:
        return Parameter(param.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in value])
    return param


class NodeParams:
    """Declare a node's parameters from ParamSpec tables, validate them now and at run time.

    Parameters
    ----------
    node : rclpy.node.Node
        The node (its parameter overrides come from ``--ros-args -p`` / ``--params-file``).
    specs : sequence of ParamSpec
        The node's table(s) concatenated.
    strict : bool
        Refuse overrides naming no parameter of the table (a typo in a YAML file must not pass
        silently), and parameter files of the command line (:func:`run_node`) without a section
        for this node. Turn off for processes composing several nodes under ``/**``.
    on_change : callable(name, value), optional
        Called after a valid runtime change of a writable parameter.

    Attributes
    ----------
    values : dict
        Current validated values (coerced to the spec types: int -> float where needed).

    Raises
    ------
    ParameterError
        A value is out of range or of the wrong type, or an unknown name (strict); the message
        names the parameter and the allowed range.
    """

    def __init__(self, node: Node, specs: Sequence[ParamSpec], *, strict: bool = True,
                 on_change: Callable[[str, Any], None] | None = None) -> None:
        self._node = node
        self.table = spec_table(specs)
        self.on_change = on_change
        overrides = getattr(node, '_parameter_overrides', None)
        overrides = overrides if overrides is not None else {}
        if strict:
            check_sections_for_node(_COMMAND_LINE_PARAMS_FILES, node.get_fully_qualified_name())
            unknown = sorted(n for n in overrides
                             if n not in self.table and n not in _ROS_OWN_PARAMS
                             and not n.startswith('qos_overrides.'))
            if unknown:
                known = ', '.join(sorted(self.table))
                raise ParameterError(f"unknown parameter '{unknown[0]}' for node "
                                     f"'{node.get_name()}' (known: {known})")
        self.values: dict[str, Any] = {}
        for name, spec in self.table.items():
            default = list(spec.default) if spec.kind is list else spec.default
            if name in overrides:
                # our message first: rclpy's own range check (descriptor) would raise a
                # multi-line InvalidParameterValueException that does not read as a usage error
                spec.validate(_plain(overrides[name].value))
                overrides[name] = _as_spec_type(spec, overrides[name])
            try:
                param = node.declare_parameter(name, default, descriptor(spec))
            except ParameterException as exc:
                raise ParameterError(f"parameter '{name}': {exc}") from None
            self.values[name] = spec.validate(_plain(param.value))
        node.add_pre_set_parameters_callback(self._to_spec_types)
        node.add_on_set_parameters_callback(self._on_set)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def _to_spec_types(self, params: list[Parameter]) -> list[Parameter]:
        return [_as_spec_type(self.table[p.name], p) if p.name in self.table else p
                for p in params]

    def _on_set(self, params) -> SetParametersResult:
        checked = {}
        for p in params:
            spec = self.table.get(p.name)
            if spec is None:
                continue                     # use_sim_time and other ROS-owned parameters
            if spec.read_only:
                return SetParametersResult(successful=False,
                                           reason=f"parameter '{p.name}' is read-only")
            try:
                checked[p.name] = spec.validate(_plain(p.value))
            except ParameterError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        self.values.update(checked)
        if self.on_change is not None:
            for name, value in checked.items():
                self.on_change(name, value)
        return SetParametersResult(successful=True)


def parameter_overrides(node: Node) -> dict[str, Any]:
    """The node's parameter overrides (``--params-file``, ``-p``) as plain values: what was set
    explicitly, which chooses the sensor profile and wins over it."""
    overrides = getattr(node, '_parameter_overrides', None) or {}
    return {name: _plain(p.value) for name, p in overrides.items()}


def _plain(value: Any) -> Any:
    """Rclpy parameter value to plain Python (arrays come back as array.array or lists)."""
    if value is None:
        return None
    if isinstance(value, (bool, int, float, str)):
        return value
    try:
        return list(value)
    except TypeError:
        return value


# ---------------------------------------------------------------------------------------- names

def in_default_namespace(node_kwargs: dict) -> dict:
    """``node_kwargs`` with the package's namespace (``/limu``) unless they name one: a node
    started without ``__ns`` resolves its relative topics there; ``-r __ns:=/robot1`` (what a
    launch ``namespace`` passes) replaces it."""
    return {'namespace': DEFAULT_NAMESPACE, **node_kwargs}


def checked_topics(node: Node, values: Mapping[str, Any], names: Sequence[str]) -> None:
    """Raise :class:`ParameterError` naming the first parameter of ``names`` whose value is no
    valid topic name in ``node`` (empty, spaces, ``//`` ...), instead of rclpy's traceback when the
    publisher or subscription is created."""
    for name in names:
        try:
            node.resolve_topic_name(values[name])
        except Exception as exc:  # noqa: BLE001 - rclpy raises several rcl error types here
            why = re.sub(r'^failed to resolve name: |, at /\S+$', '',
                         (str(exc).splitlines() or [type(exc).__name__])[0])
            raise ParameterError(f"parameter '{name}': {values[name]!r} is not a valid topic "
                                 f'name ({why})') from None


# ------------------------------------------------------------------------------------------- QoS

def stream_qos(depth: int = 100) -> QoSProfile:
    """Reliable, keep-last ``depth``: 1 kHz streams (sensor-data QoS, depth 5, drops in bursts).

    A KEEP_LAST writer does not wait for a slow reader: a subscriber that stalls delays nobody else
    and loses nothing while fewer than ``depth`` samples queue for it (primary/secondary: 10000, 10 s
    at 1 kHz); beyond that it misses the oldest (a hole in its stamps, which the secondary counts
    as ``imu_gaps``; Fast DDS raises no message-lost event for it). test_restart.py measures this.
    """
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=int(depth), durability=DurabilityPolicy.VOLATILE)


def lossless_qos(depth: int = 1000) -> QoSProfile:
    """Reliable, KEEP_ALL: for a subscriber that must not lose a sample when the publisher runs
    as fast as it is acknowledged (simulator/replay at real_time_factor 0). With KEEP_LAST a slow
    callback lets the reader's own history overwrite unread samples even though DDS delivered
    them; KEEP_ALL makes the reader stop acknowledging instead, which throttles the writer."""
    q = stream_qos(depth)
    q.history = HistoryPolicy.KEEP_ALL
    return q


def low_rate_qos(depth: int = 20) -> QoSProfile:
    """Reliable, keep-last ``depth``: GPS, truth, drift, diagnostics."""
    return stream_qos(depth)


def clock_qos() -> QoSProfile:
    """/clock: reliable depth 1 (matches rclpy's TimeSource subscription and best-effort ones)."""
    return stream_qos(1)


# ---------------------------------------------------------------------------------------- stamps

def time_from_ns(t_ns: int) -> Time:
    """builtin_interfaces/Time from int64 nanoseconds (floor: nanosec always in [0, 1e9))."""
    sec, nsec = divmod(int(t_ns), _NS)
    return Time(sec=sec, nanosec=nsec)


def ns_from_time(t: Time) -> int:
    """int64 nanoseconds of a builtin_interfaces/Time."""
    return int(t.sec) * _NS + int(t.nanosec)


# ------------------------------------------------------------------------------------- messages

def _set3(v3, xyz) -> None:
    v3.x, v3.y, v3.z = float(xyz[0]), float(xyz[1]), float(xyz[2])


def _get3(v3) -> np.ndarray:
    return np.array([v3.x, v3.y, v3.z])


def _cov(value, size: int) -> list[float]:
    arr = np.zeros(size) if value is None else np.asarray(value, np.float64).reshape(size)
    return arr.tolist()


NO_ORIENTATION_COV = [-1.0] + [0.0] * 8


def imu_msg(t_ns: int, angular_velocity, linear_acceleration, *, frame_id: str = 'limu_link',
            angular_velocity_covariance=None, linear_acceleration_covariance=None) -> Imu:
    """Imu with average rates over the sample (rad/s, m/s^2); no orientation (REP-145 cov[0]=-1)."""
    m = Imu()
    m.header.stamp = time_from_ns(t_ns)
    m.header.frame_id = frame_id
    m.orientation.w = 1.0
    m.orientation_covariance = NO_ORIENTATION_COV
    _set3(m.angular_velocity, angular_velocity)
    _set3(m.linear_acceleration, linear_acceleration)
    m.angular_velocity_covariance = _cov(angular_velocity_covariance, 9)
    m.linear_acceleration_covariance = _cov(linear_acceleration_covariance, 9)
    return m


def imu_to_arrays(m: Imu) -> tuple[int, np.ndarray, np.ndarray]:
    """``(t_ns, angular_velocity (3,), linear_acceleration (3,))`` of an Imu message."""
    return ns_from_time(m.header.stamp), _get3(m.angular_velocity), _get3(m.linear_acceleration)


def navsatfix_msg(t_ns: int, lla, sigma_enu, status: int = NavSatStatus.STATUS_FIX, *,
                  frame_id: str = 'gps') -> NavSatFix:
    """NavSatFix from ``lla`` (rad, rad, m) and ENU position sigmas (m): degrees on the wire,
    covariance diag(sigma^2), type DIAGONAL_KNOWN."""
    m = NavSatFix()
    m.header.stamp = time_from_ns(t_ns)
    m.header.frame_id = frame_id
    m.status.status = int(status)
    m.status.service = NavSatStatus.SERVICE_GPS
    m.latitude, m.longitude, m.altitude = math.degrees(lla[0]), math.degrees(lla[1]), float(lla[2])
    cov = np.zeros(9)
    cov[[0, 4, 8]] = np.broadcast_to(np.asarray(sigma_enu, np.float64), (3,)) ** 2
    m.position_covariance = cov.tolist()
    m.position_covariance_type = NavSatFix.COVARIANCE_TYPE_DIAGONAL_KNOWN
    return m


def navsatfix_to_arrays(m: NavSatFix) -> tuple[int, np.ndarray, np.ndarray, int]:
    """``(t_ns, lla (rad, rad, m), position_covariance (3, 3) ENU m^2, status)``."""
    lla = np.array([math.radians(m.latitude), math.radians(m.longitude), m.altitude])
    return (ns_from_time(m.header.stamp), lla, np.array(m.position_covariance).reshape(3, 3),
            int(m.status.status))


def twist_cov_msg(t_ns: int, vel_n, sigma_vel, *, frame_id: str = 'enu'
                  ) -> TwistWithCovarianceStamped:
    """GPS velocity (ENU, m/s) with diag(sigma^2); angular part unmeasured (variance 1e12)."""
    m = TwistWithCovarianceStamped()
    m.header.stamp = time_from_ns(t_ns)
    m.header.frame_id = frame_id
    _set3(m.twist.twist.linear, vel_n)
    cov = np.zeros(36)
    cov[[0, 7, 14]] = np.broadcast_to(np.asarray(sigma_vel, np.float64), (3,)) ** 2
    cov[[21, 28, 35]] = 1e12
    m.twist.covariance = cov.tolist()
    return m


def twist_cov_to_arrays(m: TwistWithCovarianceStamped) -> tuple[int, np.ndarray, np.ndarray]:
    """``(t_ns, linear (3,), covariance (6, 6))``."""
    return (ns_from_time(m.header.stamp), _get3(m.twist.twist.linear),
            np.array(m.twist.covariance).reshape(6, 6))


def odometry_msg(t_ns: int, pos_n, quat_nb, vel_b, omega_b, *, frame_id: str = 'enu',
                 child_frame_id: str = 'limu_link', pose_covariance=None,
                 twist_covariance=None) -> Odometry:
    """Odometry: ENU position (m) and attitude ``quat_nb`` (xyzw) in ``frame_id``; twist in body."""
    m = Odometry()
    m.header.stamp = time_from_ns(t_ns)
    m.header.frame_id = frame_id
    m.child_frame_id = child_frame_id
    p = m.pose.pose.position
    p.x, p.y, p.z = (float(v) for v in pos_n)
    q = m.pose.pose.orientation
    q.x, q.y, q.z, q.w = (float(v) for v in quat_nb)
    m.pose.covariance = _cov(pose_covariance, 36)
    _set3(m.twist.twist.linear, vel_b)
    _set3(m.twist.twist.angular, omega_b)
    m.twist.covariance = _cov(twist_covariance, 36)
    return m


def odometry_to_arrays(m: Odometry) -> dict[str, Any]:
    """Odometry as ``t_ns, pos_n, quat_nb (xyzw), vel_b, omega_b, pose_covariance (6, 6)``."""
    q = m.pose.pose.orientation
    return {'t_ns': ns_from_time(m.header.stamp), 'pos_n': _get3(m.pose.pose.position),
            'quat_nb': np.array([q.x, q.y, q.z, q.w]), 'vel_b': _get3(m.twist.twist.linear),
            'omega_b': _get3(m.twist.twist.angular),
            'pose_covariance': np.array(m.pose.covariance).reshape(6, 6)}


def vector3_msg(t_ns: int, xyz, *, frame_id: str = 'limu_link') -> Vector3Stamped:
    """Vector3Stamped (e.g. drift rad/s, angle rad)."""
    m = Vector3Stamped()
    m.header.stamp = time_from_ns(t_ns)
    m.header.frame_id = frame_id
    _set3(m.vector, xyz)
    return m


def vector3_to_array(m: Vector3Stamped) -> tuple[int, np.ndarray]:
    """``(t_ns, xyz (3,))``."""
    return ns_from_time(m.header.stamp), _get3(m.vector)


LEVELS = {'OK': 0, 'WARN': 1, 'ERROR': 2, 'STALE': 3}      # DiagnosticStatus constants


def diagnostic_status(name: str, level: int | str, message: str,
                      values: Mapping[str, Any] | None = None, *,
                      hardware_id: str = '') -> DiagnosticStatus:
    """One DiagnosticStatus; ``level`` 0..3 or 'OK'/'WARN'/'ERROR'/'STALE'; values -> KeyValue."""
    lvl = LEVELS[level] if isinstance(level, str) else int(level)
    if lvl not in LEVELS.values():
        raise ValueError(f'diagnostic level must be 0..3 or a name, got {level!r}')
    st = DiagnosticStatus(name=name, message=message, hardware_id=hardware_id)
    st.level = bytes([lvl])            # the message field is a ROS 'byte'
    st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in (values or {}).items()]
    return st


def diagnostics_msg(t_ns: int, statuses: Sequence[DiagnosticStatus]) -> DiagnosticArray:
    """DiagnosticArray stamped ``t_ns``."""
    m = DiagnosticArray()
    m.header.stamp = time_from_ns(t_ns)
    m.status = list(statuses)
    return m


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f'{v:.6g}'
    if isinstance(v, np.ndarray):
        return np.array2string(v, precision=6, separator=',')
    return str(v)


class DiagnosticsSchedule:
    """/diagnostics that a data backlog cannot starve.

    The node's timer (``create_timer(period_s, ...)``) reaches the executor behind every queued
    message, so under a backlog it does not run for seconds. :meth:`poll`, called by the data path
    per message (one ``time.monotonic()``), publishes when nothing was published for 1.5 periods
    of wall time; otherwise the timer does it, through :meth:`publish`.
    """

    def __init__(self, period_s: float, publish: Callable[[], None]) -> None:
        self.period_s = float(period_s)
        self._publish = publish
        self._due = time.monotonic() + 1.5 * self.period_s
        self.n_from_data_path = 0
        self.n_published = 0          # counted before the callback: its message carries its number

    def publish(self) -> None:
        """Publish now (the timer's callback)."""
        self._due = time.monotonic() + 1.5 * self.period_s
        self.n_published += 1
        self._publish()

    def poll(self) -> None:
        """Publish if overdue (the data path, per message)."""
        if time.monotonic() >= self._due:
            self.n_from_data_path += 1
            self.publish()


class EndWithInput:
    """Completes :attr:`done` (exit code 0 through :func:`run_node`) once the ``topic`` had a
    publisher, has none left, and ``count()`` (the node's input messages) has not moved for
    ``idle_s`` wall seconds: the node has taken everything its input sent (a reader's history keeps
    the samples its writer delivered after the writer is gone). Checked 4 times a second on the
    steady clock (sim time stops with its source)."""

    def __init__(self, node: Node, topic: str, idle_s: float, count: Callable[[], int]) -> None:
        from rclpy.clock import Clock, ClockType
        from rclpy.task import Future

        self.done = Future()
        self._node, self._topic, self._idle_s, self._count = node, topic, idle_s, count
        self._had_publisher = False
        self._last = (count(), time.monotonic())
        node.create_timer(0.25, self._check, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _check(self) -> None:
        if self.done.done():
            return
        now, n = time.monotonic(), self._count()
        if n != self._last[0]:
            self._last = (n, now)
        if self._node.count_publishers(self._topic) > 0:
            self._had_publisher = True
        elif self._had_publisher and now - self._last[1] >= self._idle_s:
            self._node.get_logger().info(f'input {self._topic} ended ({n} messages): exiting')
            self.done.set_result(0)


# ------------------------------------------------------------------------------------------ main

_RCL_PROBLEM = re.compile(r"Couldn't parse params file: '--params-file (?P<file>.*?)'\. "
                          r'Error: (?P<problem>.*?)(?:, at /[^,]*)*$', re.S)


def init_ros(args: Sequence[str], **kwargs) -> list:
    """``rclpy.init`` after reading the ``--params-file`` files of ``args`` ourselves.

    Returns the parsed files (:class:`~limu_damping.params.files.ParamsFile`). A missing or
    malformed file, or any argument rcl refuses, raises :class:`ParameterError` with one line
    (rcl's own multi-line error and its log line are not shown).
    """
    files = [read_params_file(f) for f in params_files_in_args(list(args))]
    saved = os.dup(2)
    with tempfile.TemporaryFile() as rcl_log:
        os.dup2(rcl_log.fileno(), 2)          # rcl logs its refusal to fd 2 before raising
        try:
            rclpy.init(args=list(args), **kwargs)
        except Exception as exc:  # noqa: BLE001 - rclpy raises RCLError (not importable portably)
            text = ' '.join(str(exc).split())
            m = _RCL_PROBLEM.search(text)
            if m:
                raise ParameterError(f"params file {m['file']}: {m['problem']}") from None
            raise ParameterError('invalid ROS arguments: '
                                 + re.sub(r'(, at /\S+)+$', '', text)) from None
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            rcl_log.seek(0)
            captured = rcl_log.read()
        if captured and rclpy.ok(context=kwargs.get('context')):
            sys.stderr.buffer.write(captured)      # a successful init's warnings stay visible
            sys.stderr.flush()
    return files


@contextlib.contextmanager
def stop_signals():
    """SIGINT and SIGTERM append to the yielded list instead of raising: a spin loop polls it.

    rclpy's own handlers would raise KeyboardInterrupt (or invalidate the context) inside whichever
    callback happens to run, mid-publish. After a stop signal the repeats are ignored until the
    process exits: ``ros2 launch`` forwards its own SIGINT to a node the terminal's Ctrl-C has
    already reached. SIG_IGN rather than a Python handler, because Python's finalization resets
    those to SIG_DFL and a repeat landing then would kill the process (exit code -2, "process has
    died"). Without a stop signal the caller's handlers come back.
    """
    stop: list[bool] = []
    previous = {sig: signal.signal(sig, lambda *_: stop.append(True))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, signal.SIG_IGN if stop else handler)


def run_node(node_factory: Callable[[], Node], args: list[str] | None = None, *,
             name: str | None = None) -> int:
    """Create the node, spin it with an EventsExecutor, return the process exit code.

    The node may end the run itself by completing ``node.done`` (an ``rclpy.task.Future``) with an
    integer exit code (e.g. the simulator after ``duration_s``). SIGINT/SIGTERM shut down cleanly
    (exit 0), repeated ones included (:func:`stop_signals`). A :class:`ParameterError` at start-up
    -- a bad value, a missing or malformed parameter file, a file without a section for this node
    -- prints one line
    ``<name>: error: ...`` and returns 2 (``name`` defaults to the factory's ``__name__``).
    """
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    prog = name or getattr(node_factory, '__name__', 'node')
    try:
        files = init_ros(args if args is not None else sys.argv,
                         signal_handler_options=SignalHandlerOptions.NO)
    except ParameterError as exc:
        print(f'{prog}: error: {exc}', file=sys.stderr, flush=True)
        return 2
    _COMMAND_LINE_PARAMS_FILES[:] = files
    node = None
    code = 0
    with stop_signals() as stop:       # the spin loop below sees a signal within 0.1 s
        try:
            try:
                node = node_factory()
            except ParameterError as exc:
                print(f'{prog}: error: {exc}', file=sys.stderr, flush=True)
                return 2
            except (KeyboardInterrupt, ExternalShutdownException):
                return 0                  # stopped while starting up: a clean, quiet exit
            if stop:
                return 0                  # a signal arrived while the node was being built
            executor = EventsExecutor()
            executor.add_node(node)
            done = getattr(node, 'done', None)
            try:
                # Short timeouts: the loop notices a signal (``stop``) or the node finishing
                # (``node.done``); without a timeout the EventsExecutor was also seen not to return
                # after the future completed from inside a timer callback.
                while rclpy.ok() and not stop and not (done is not None and done.done()):
                    if done is not None:
                        executor.spin_until_future_complete(done, timeout_sec=0.1)
                    else:
                        executor.spin_once(timeout_sec=0.1)
                if done is not None and done.done() and not stop:
                    code = int(done.result() or 0)
            except (KeyboardInterrupt, ExternalShutdownException):
                code = 0
            finally:
                executor.shutdown()
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
    return code
