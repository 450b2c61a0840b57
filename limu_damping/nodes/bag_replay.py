"""``bag_replay`` node: publish a recorded rosbag2 bag onto live topics with its original timing.

The bag's CDR bytes are published as they are (``Publisher.publish(bytes)`` is rclpy's raw path:
no deserialization and no re-serialization), so header stamps and every field on the wire are
bit-identical to the recording. Timing: message ``k`` with bag time ``t_k`` goes out at wall time
``wall_0 + (t_k - t_0) / rate`` (at most ``schedule_slack_s`` = 2 ms early: messages due that soon
go out together instead of one sleep each); the schedule is absolute, so a late message does not
delay the others. ``rate = 0`` publishes as fast as the subscribers accept (RELIABLE + KEEP_ALL writers:
``publish()`` blocks while a reader has not acknowledged, which is DDS' own flow control).

/clock (``rosgraph_msgs/Clock``) is published from the bag time, at most ``clock_rate_hz`` per
bag second and always before the message that advances it, so a node on ``use_sim_time`` never
sees a message from its future. The bag's own ``/clock`` topic is not replayed (the replayer is the
clock source). With ``loop`` the bag starts again at its first message: bag time, and so /clock and
every header stamp, jump backwards -- the nodes downstream must handle it (docs/algorithms.md, Conventions).

Topics are selected with ``topics`` (names as in the bag, comma or space separated; empty = all).
They are published in the replayer's namespace (``/limu`` unless ``-r __ns:=/robot1`` or a launch
``namespace`` moves it): a recorded ``<bag_namespace>/X`` (``/limu/imu/raw``) and the GNSS topics of
the package's layout (``/gps/fix``, ``/gps/vel``) become the relative ``X`` (``/robot1/imu/raw``);
``/clock``, ``/diagnostics`` and names outside ``bag_namespace`` keep their recorded name
(:func:`limu_damping.params.topics.relative_name`). ``remap`` (``FROM:=TO`` pairs, comma or space
separated, FROM as in the bag) renames one explicitly; a relative TO also lands in the namespace.
ROS string arrays do not fit the shared ParamSpec tables (lists are float lists there), hence plain
strings.

Flow control through a chain (``flow_control``; on by default at ``rate = 0``): KEEP_ALL only
throttles the replayer against its *direct* readers; a node that acknowledges a sample into its own
10 s input queue lets the replayer run on, and a slower node further down then loses samples when
its queue overflows (measured: rate 0 into primary -> secondary lost most of the corrected stream).
With flow control the replayer also subscribes to ``flow_topics`` -- stamped outputs at the end of
the chain, by default drift (primary, every epoch) and nav/odometry (secondary, 10 Hz) in the
replayer's namespace
-- and holds a message while its bag time is more than ``flow_window_s`` ahead of the slowest of
those topics that has published yet (auto: only when one of them has a publisher when the
playback starts; ``on``: always). Every queue in the chain then holds at most that window (3 s,
against 10 s queues): lossless at whatever speed the chain sustains. If no progress arrives for
``flow_timeout_s`` (a topic that never publishes, a node that died) the gate opens for good, with a
warning. With ``loop`` the gate restarts with every pass.

A bag that cannot be read (no metadata.yaml, unknown storage, truncated file) is refused at start-up
with one line on stderr and exit code 2. At the end the node prints one line per topic with the
number of messages published.
"""
from __future__ import annotations

import importlib
import math
import re
import struct
import sys
import threading
import time
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import HistoryPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock

from limu_damping.io.bag import BagError, BagReader
from limu_damping.nodes import common
from limu_damping.params.exit_codes import NOT_ACKNOWLEDGED
from limu_damping.params.lifetime import start_specs
from limu_damping.params.spec import ParameterError, ParamSpec
from limu_damping.params.topics import BAG_NAMESPACE, bag_name, in_namespace, relative_name

NODE_NAME = 'bag_replay'
_NS = 1_000_000_000

REPLAY_SPECS = (
    ParamSpec('bag', '', 'rosbag2 bag directory to replay (MCAP or sqlite3 storage).'),
    ParamSpec('rate', 1.0, 'Playback rate factor (bag seconds per wall second); 0 = as fast as '
              'the subscribers accept (RELIABLE + KEEP_ALL flow control).', low=0.0, high=1000.0),
    ParamSpec('loop', False, 'Start again at the first message after the last one (bag time '
              'jumps backwards).'),
    ParamSpec('loops', 0, 'With loop: number of passes, 0 = until shut down.', low=0),
    ParamSpec('topics', '', 'Topics to replay, comma or space separated; empty = every topic.'),
    ParamSpec('remap', '', 'Topic renames FROM:=TO, comma or space separated (FROM as in the bag; '
              'a relative TO is in the namespace of the node).'),
    ParamSpec('bag_namespace', BAG_NAMESPACE, "Namespace of the package's topics in the bag: "
              '<bag_namespace>/X (and /gps/fix, /gps/vel) is published as X in the namespace of '
              'the node; / = every recorded name.'),
    ParamSpec('clock', True, 'Publish /clock from the bag time.'),
    ParamSpec('clock_rate_hz', 100.0, 'Maximum /clock messages per second of bag time.', low=0.0,
              low_open=True, high=100000.0),
    ParamSpec('qos_depth', 10000, 'History depth of the RELIABLE writers: a KEEP_LAST writer '
              'discards samples a reader has not acknowledged once this many are newer, so it must '
              "cover the largest backlog of a subscriber (10 s at 1 kHz, as the nodes' input "
              'queues; 1000 lost 40 % of a 2x replay into the live primary).', low=100,
              high=1000000),
    *start_specs(0.3),
    ParamSpec('wait_topics', '', 'Topics (as in the bag, comma or space separated) that each need '
              'min_subscribers matched subscribers before playback starts; empty = the Imu '
              'topics (every topic if the selection has none). A reader that matches after the '
              'start misses the first messages (volatile QoS).'),
    ParamSpec('schedule_slack_s', 0.002, 'A message due within this many wall seconds goes out now '
              'instead of after a sleep: at 3x a sleep per message (a wake-up every 0.33 ms) cost '
              'the replayer about as much CPU as the publishing; messages leave at most this early, '
              'in short bursts.', low=0.0, high=0.1),
    ParamSpec('flow_control', 'auto', 'Hold the playback to the progress of the chain (see the '
              'module docstring): auto = on at rate 0 only.', choices=('auto', 'on', 'off')),
    ParamSpec('flow_topics', 'drift nav/odometry', 'Stamped output topics whose '
              'progress paces the playback (comma or space separated; relative = in the namespace '
              'of the node).'),
    ParamSpec('flow_window_s', 3.0, 'Largest lead of the playback over the slowest flow topic, bag '
              "s (must stay below the nodes' 10 s input queues).", low=0.1, high=60.0),
    ParamSpec('flow_timeout_s', 10.0, 'Wall seconds without progress after which the gate opens for '
              'good (with a warning).', low=0.1, high=3600.0),
    ParamSpec('ack_timeout_s', 60.0, 'At the end, longest wait for every reliable reader to '
              'acknowledge the last messages before the node exits, wall s per writer (a reader '
              'that lags the playback, e.g. a node on a loaded machine, still gets the tail); a '
              'writer not acknowledged in time is named, with how many of its messages may be lost, '
              'and the exit code is 5.',
              low=0.0, high=3600.0),
)

_IMU_TYPE = 'sensor_msgs/msg/Imu'
_TIME = struct.Struct('<iI')     # CDR little-endian int32 sec, uint32 nanosec after the header


def stamp_from_cdr(data: bytes) -> int | None:
    """int64 ns of the ``builtin_interfaces/Time`` that opens a CDR message (None if too short).

    Valid for every message type whose first field is a header or a Time (all of the package's
    topics).
    """
    if len(data) < 12 or data[1] != 1:           # 4-byte encapsulation header: CDR_LE only
        return None
    sec, nsec = _TIME.unpack_from(data, 4)
    return sec * _NS + nsec


class FlowGate:
    """Holds the playback while it leads the slowest flow topic by more than ``window_ns``.

    ``on_stamp`` runs in the executor thread (raw subscriptions), ``wait_until`` in the playback
    thread; a :class:`threading.Event` passes the news.
    """

    def __init__(self, window_ns: int, timeout_s: float, stop: threading.Event, logger) -> None:
        self.window_ns = window_ns
        self.timeout_s = timeout_s
        self.stop = stop
        self.logger = logger
        self.latest: dict[str, int] = {}
        self.ceiling: int | None = None   # newest bag time published in this pass
        self.start: int | None = None     # first bag time of this pass
        self.event = threading.Event()
        self.open = False                 # opened for good after a timeout
        self.n_waits = 0
        self.wait_s = 0.0

    def new_pass(self) -> None:
        """Forget the progress of the previous pass (bag time starts again)."""
        self.latest = {}
        self.ceiling = self.start = None

    def on_stamp(self, topic: str, t_ns: int | None) -> None:
        ceiling = self.ceiling
        if t_ns is None or ceiling is None or t_ns > ceiling:
            return                        # not ours, or from a previous pass
        if t_ns > self.latest.get(topic, -1):
            self.latest[topic] = t_ns
            self.event.set()

    def published(self, t_ns: int) -> None:
        if self.start is None:
            self.start = t_ns
        if self.ceiling is None or t_ns > self.ceiling:
            self.ceiling = t_ns

    def progress(self) -> int | None:
        latest = self.latest
        return min(latest.values()) if latest else self.start

    def wait_until(self, t_ns: int) -> None:
        """Return when ``t_ns`` is within the window of the chain's progress (or the gate opened)."""
        if self.open:
            return
        prog = self.progress()
        if prog is None or t_ns - prog <= self.window_ns:
            return
        self.n_waits += 1
        t0 = time.monotonic()
        last_news = t0
        while not self.stop.is_set():
            self.event.clear()
            prog = self.progress()
            if prog is None or t_ns - prog <= self.window_ns:
                break
            if self.event.wait(0.05):
                last_news = time.monotonic()
            elif time.monotonic() - last_news > self.timeout_s:
                self.open = True
                self.logger.warning(
                    f'flow control: no progress on the flow topics for {self.timeout_s:g} s '
                    f'(latest {self.latest or "none"}); playing on without it')
                break
        self.wait_s += time.monotonic() - t0


def message_class(msgtype: str):
    """Rclpy message class of a ``pkg/msg/Name`` type string (None when not importable here)."""
    try:
        pkg, kind, name = msgtype.split('/')
        return getattr(importlib.import_module(f'{pkg}.{kind}'), name)
    except (ValueError, ImportError, AttributeError):
        return None


def parse_topics(text: str) -> list[str]:
    """Topic list from a comma/space separated string (order kept, duplicates dropped)."""
    return list(dict.fromkeys(t for t in re.split(r'[,\s]+', text.strip()) if t))


def parse_remap(text: str) -> dict[str, str]:
    """``{from: to}`` from ``FROM:=TO`` items separated by commas or spaces."""
    out: dict[str, str] = {}
    for item in parse_topics(text):
        src, sep, dst = item.partition(':=')
        if not sep or not src or not dst:
            raise ParameterError(f"parameter 'remap' item {item!r} is not FROM:=TO")
        out[src] = dst
    return out


class BagReplay(Node):
    """Publishes a bag's topics with their timing scaled by ``rate``; see the module docstring.

    Attributes
    ----------
    done : rclpy.task.Future
        Completed with the exit code when playback has finished.
    published : dict
        Output topic -> messages published so far (/clock included when published).
    passes : int
        Completed passes over the bag.
    """

    def __init__(self, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **common.in_default_namespace(node_kwargs))
        self.params = common.NodeParams(self, REPLAY_SPECS)
        p = self.params.values
        if not p['bag']:
            raise ParameterError("parameter 'bag' is empty: give the bag directory")
        if not p['bag_namespace'].startswith('/'):
            raise ParameterError(f"parameter 'bag_namespace': {p['bag_namespace']!r} is not an "
                                 "absolute namespace (e.g. /limu, or / for every recorded name)")
        remap = parse_remap(p['remap'])
        try:
            self.reader = BagReader(p['bag'])
        except BagError as exc:
            raise ParameterError(str(exc)) from None
        bag_topics = self.reader.topics
        wanted = parse_topics(p['topics'])
        missing = [t for t in wanted if t not in bag_topics]
        if missing:
            raise ParameterError(f"parameter 'topics': bag {p['bag']} has no topic "
                                 f"{missing[0]!r} (topics: {', '.join(sorted(bag_topics))})")
        selected = wanted or sorted(bag_topics)
        self.in_topics: list[str] = []
        self._pubs: dict[str, Any] = {}
        self.published: dict[str, int] = {}
        qos = common.stream_qos(p['qos_depth'])
        if p['rate'] == 0.0:
            qos.history = HistoryPolicy.KEEP_ALL
        for topic in selected:
            if topic == '/clock' and bag_topics[topic].msgtype == 'rosgraph_msgs/msg/Clock':
                continue                   # the replayer itself is the clock source
            cls = message_class(bag_topics[topic].msgtype)
            if cls is None:
                if wanted:
                    raise ParameterError(f"parameter 'topics': type {bag_topics[topic].msgtype} "
                                         f'of {topic} is not available here')
                self.get_logger().warning(f'skipping {topic}: type '
                                          f'{bag_topics[topic].msgtype} not available here')
                continue
            out = remap.get(topic, relative_name(topic, p['bag_namespace']))
            common.checked_topics(self, {'remap': out}, ('remap',))
            self._pubs[topic] = self.create_publisher(cls, out, qos)
            self.published.setdefault(self._pubs[topic].topic_name, 0)
            self.in_topics.append(topic)
        if not self.in_topics:
            raise ParameterError(f"parameter 'topics': nothing to replay in {p['bag']}")
        self._imu_topics = [t for t in self.in_topics if bag_topics[t].msgtype == _IMU_TYPE]
        wait_topics = parse_topics(p['wait_topics'])
        unknown = [t for t in wait_topics if t not in self._pubs]
        if unknown:
            raise ParameterError(f"parameter 'wait_topics': {unknown[0]!r} is not replayed "
                                 f"(replayed: {', '.join(self._pubs)})")
        self._wait_pubs = [self._pubs[t] for t in (wait_topics or self._imu_topics or self.in_topics)]
        self.pub_clock = None
        if p['clock']:
            self.pub_clock = self.create_publisher(Clock, '/clock', common.clock_qos())
            self.published.setdefault('/clock', 0)
        self.passes = 0
        self.unacknowledged: list[str] = []   # writers whose readers did not all acknowledge the end
        self.played_bag_s = 0.0           # bag time played, s (all passes)
        self.pass_bag_s: float | None = None
        self.wall_play_s = 0.0            # wall time from the first to the last message, s
        self._wall_start: float | None = None
        self.done = Future()
        self._stop = threading.Event()
        self.gate = None
        if p['flow_control'] == 'on' or (p['flow_control'] == 'auto' and p['rate'] == 0.0):
            self._start_flow_gate(p)
        self._thread = threading.Thread(target=self._play_safe, name='bag_replay', daemon=True)
        self._thread.start()
        self.get_logger().info(
            f"replaying {p['bag']}: {len(self.in_topics)} topics, "
            f"{sum(bag_topics[t].count for t in self.in_topics)} messages, rate {p['rate']:g}"
            f"{', loop' if p['loop'] else ''}: "
            + ', '.join(f'{t} -> {self._pubs[t].topic_name}' for t in self.in_topics))

    def _start_flow_gate(self, p) -> None:
        from limu_damping.io.bag import TOPICS
        self.gate = FlowGate(int(p['flow_window_s'] * _NS), p['flow_timeout_s'], self._stop,
                             self.get_logger())
        for topic in parse_topics(p['flow_topics']):
            common.checked_topics(self, {'flow_topics': topic}, ('flow_topics',))
            # the type from the package's table: the name as a bag of this node's namespace has it
            ours = in_namespace(self.resolve_topic_name(topic), self.get_namespace())
            cls = message_class(TOPICS.get(bag_name(ours), TOPICS.get(topic, '')))
            if cls is None:
                raise ParameterError(f"parameter 'flow_topics': no known message type for {topic!r}")
            self.create_subscription(
                cls, topic, lambda data, _t=topic, _on=self.gate.on_stamp: _on(_t, stamp_from_cdr(data)),
                common.low_rate_qos(), raw=True)

    # -- playback (own thread: sleeping to the schedule must not hold the executor) --------------
    def _play_safe(self) -> None:
        code = 0
        try:
            code = self._play()
        except BagError as exc:     # damaged data past the index: one line, non-zero exit
            print(f'{NODE_NAME}: error: {exc}', file=sys.stderr, flush=True)
            code = 1
        except Exception as exc:  # noqa: BLE001 - e.g. the context shut down under us
            if not self._stop.is_set():
                print(f'{NODE_NAME}: error: {type(exc).__name__}: {exc}', file=sys.stderr,
                      flush=True)
                code = 1
        if not self.done.done():
            self.done.set_result(code)

    def _wait_for_subscribers(self) -> None:
        p = self.params.values
        need = p['min_subscribers']
        if need <= 0:
            return
        watched = self._wait_pubs
        pubs = list(self._pubs.values()) + ([self.pub_clock] if self.pub_clock else [])
        t_end = time.monotonic() + p['wait_timeout_s'] if p['wait_timeout_s'] > 0 else math.inf
        logged = False
        while not self._stop.is_set():
            # and every subscriber the graph knows of on any replayed topic has matched our writer
            # (a GPS reader of the secondary matched late lost or delayed the first fixes)
            if (all(pub.get_subscription_count() >= need for pub in watched)
                    and all(pub.get_subscription_count() >= self.count_subscribers(pub.topic_name)
                            for pub in pubs)):
                self._stop.wait(p['start_delay_s'])
                return
            if time.monotonic() >= t_end:
                self.get_logger().warning(
                    f"{p['wait_timeout_s']:g} s without {need} subscriber(s) on "
                    f"{', '.join(pub.topic_name for pub in watched)}; starting anyway")
                return
            if not logged:
                logged = True
                self.get_logger().info(
                    f"waiting for {need} subscriber(s) on "
                    f"{', '.join(pub.topic_name for pub in watched)} (min_subscribers; 0 = do "
                    'not wait)')
            self._stop.wait(0.01)

    def _play(self) -> int:
        p = self.params.values
        self._wait_for_subscribers()
        if self.gate is not None and p['flow_control'] == 'auto' and not any(
                self.count_publishers(t) for t in parse_topics(p['flow_topics'])):
            # nothing downstream publishes progress (e.g. a plain subscriber): KEEP_ALL alone
            self.get_logger().info('flow control off: no publisher on ' + p['flow_topics'])
            self.gate = None
        rate = p['rate']
        clock_period_ns = int(_NS / p['clock_rate_hz'])
        while not self._stop.is_set():
            if self.gate is not None:
                self.gate.new_pass()
            self._play_pass(rate, clock_period_ns)
            if self.pass_bag_s is not None:
                self.played_bag_s += self.pass_bag_s
            if self._stop.is_set():
                break
            self.passes += 1
            if not p['loop'] or (p['loops'] and self.passes >= p['loops']):
                break
        self._finish()
        if self.unacknowledged:
            print(f'{NODE_NAME}: error: {self.unacknowledged_text()}', file=sys.stderr, flush=True)
            return NOT_ACKNOWLEDGED
        return 0

    def unacknowledged_text(self) -> str:
        """One line: the writers whose readers did not acknowledge the end, with how many of their
        messages may be lost (at most the writer's history depth, and at most what it published)."""
        depth = self.params.values['qos_depth']
        parts = []
        for topic in self.unacknowledged:
            n = self.published.get(topic, 0)
            parts.append(f'{topic} (published {n}, up to {min(n, depth)} of the last not '
                         'acknowledged)')
        return (f"{len(self.unacknowledged)} writer(s) not acknowledged by every reader within "
                f"ack_timeout_s ({self.params.values['ack_timeout_s']:g} s): " + ', '.join(parts))

    def _play_pass(self, rate: float, clock_period_ns: int) -> None:
        pubs, counts = self._pubs, self.published
        out_name = {t: pub.topic_name for t, pub in pubs.items()}
        clock = self.pub_clock
        last_clock = None
        t0 = wall0 = None
        sleep, now, stop, gate = time.sleep, time.monotonic, self._stop, self.gate
        slack = self.params.values['schedule_slack_s']
        for topic, _msgtype, t_ns, raw in self.reader.raw_messages(self.in_topics):
            if stop.is_set():
                return
            if t0 is None:
                t0, wall0 = t_ns, now()
                if self._wall_start is None:
                    self._wall_start = wall0
            if rate > 0.0:
                delay = wall0 + (t_ns - t0) / (rate * _NS) - now()
                if delay > slack:
                    sleep(delay)
            if gate is not None:
                gate.wait_until(t_ns)
                gate.published(t_ns)
            if clock is not None and (last_clock is None or t_ns - last_clock >= clock_period_ns
                                      or t_ns < last_clock):
                clock.publish(Clock(clock=common.time_from_ns(t_ns)))
                counts['/clock'] += 1
                last_clock = t_ns
            pubs[topic].publish(bytes(raw))
            counts[out_name[topic]] += 1
            self.pass_bag_s = (t_ns - t0) / _NS
        if self._wall_start is not None:
            self.wall_play_s = now() - self._wall_start

    def _finish(self) -> None:
        # Reliable readers get the tail before the process exits: its writers go with it.
        timeout = Duration(seconds=self.params.values['ack_timeout_s'])
        for pub in list(self._pubs.values()) + ([self.pub_clock] if self.pub_clock else []):
            if not pub.wait_for_all_acked(timeout) and not self._stop.is_set():
                self.unacknowledged.append(pub.topic_name)
        if self.unacknowledged:
            self.get_logger().error(self.unacknowledged_text())
        self.get_logger().info(f'finished after {self.passes} pass(es): ' + ', '.join(
            f'{t} {n}' for t, n in self.published.items()))
        if self.gate is not None:
            self.get_logger().info(f'flow control: held {self.gate.n_waits} time(s), '
                                   f'{self.gate.wait_s:.1f} s in all'
                                   + (' (opened after a timeout)' if self.gate.open else ''))

    def summary_lines(self) -> list[str]:
        """One line per output topic: ``published <count> <topic>``; ``unacknowledged <topic>`` for a
        writer whose readers did not all acknowledge the end (see ``ack_timeout_s``); then
        ``played <bag s> s of bag time in <wall s> s wall (<factor>x real time)``."""
        lines = [f'published {n:9d} {t}' for t, n in self.published.items()]
        depth = self.params.values['qos_depth']
        lines += [f'unacknowledged {t} (up to {min(self.published.get(t, 0), depth)})'
                  for t in self.unacknowledged]
        if self.wall_play_s > 0.0:
            lines.append(f'played {self.played_bag_s:.3f} s of bag time in {self.wall_play_s:.3f} s '
                         f'wall ({self.played_bag_s / self.wall_play_s:.2f}x real time)')
        return lines

    def destroy_node(self) -> None:
        """Stop the playback thread first (SIGINT), then close the bag and the node."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self.reader.close()
        super().destroy_node()


def main(args: list[str] | None = None, parameter_overrides: list | None = None) -> int:
    """Console script ``bag_replay`` (``--ros-args -p bag:=DIR -p rate:=2.0 ...``).

    Prints the per-topic published counts on stdout at the end; exit code 0, 2 with one line on
    stderr for a bag it cannot read or a bad parameter, 5 when readers did not acknowledge every
    message within ``ack_timeout_s`` (the line says how many may be lost).
    """
    holder: dict[str, BagReplay] = {}

    def bag_replay():
        node = BagReplay(parameter_overrides=parameter_overrides)
        holder['node'] = node
        return node

    code = common.run_node(bag_replay, args)
    node = holder.get('node')
    if node is not None:
        print('\n'.join(node.summary_lines()), flush=True)
    return code


if __name__ == '__main__':
    sys.exit(main())
