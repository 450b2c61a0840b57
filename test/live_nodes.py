"""The live-test harness: nodes as OS processes over DDS, fed and observed from this process.

Not a test module. What every live test uses:

* :func:`start` / :func:`stop` / :func:`stop_all`: a node module with ``-p`` overrides as a process,
  ended with SIGINT (or SIGKILL) and its log returned.
* :class:`Probe`: this process's own rclpy context, node and EventsExecutor; subscriptions that
  record (``rec[topic]``), publishers, and the waits:

  - :meth:`Probe.wait_matched`: our publishers until their readers have matched, our subscriptions
    until their writers have (counted on the endpoint itself, not in the graph);
  - :meth:`Probe.wait_node_outputs`: the nodes' own handshake -- each node reports in /diagnostics
    how many readers its output writer has matched (``output_subscribers``,
    ``odometry_subscribers``): a link between two nodes is ready only when the writer says so;
  - :meth:`Probe.drain_quiet` (until nothing new arrives for a while) and :meth:`Probe.drain`
    (until a given stamp arrived): the tail of a chain that lags its feed under load.

* :class:`Feed`: publishes stamped messages in data-time order at an *acknowledged pace*: no hop
  of the chain more than ``lead_s`` of data behind its upstream (:meth:`Probe.progress`),
  optionally also capped to ``pace`` data seconds per wall second. A loaded machine slows the feed instead of
  overflowing a node's queue, so what a test asserts about loss does not depend on the load.

Real-time windows left (a node killed while the data flows on, a consumer stalled for a given wall
time) are stated in the docstrings of their tests and sized for a load average of 15 on 2 cores.
"""
from __future__ import annotations

import signal
import subprocess
import sys
import time

import rclpy
from rclpy.experimental import EventsExecutor

# Longest wall wait for a node to start and its endpoints to match: a Python node with numba and
# rclpy imports takes 2-4 s unloaded and up to ~8x that at load 15 on 2 cores.
START_TIMEOUT_S = 90.0
# The hops of primary -> secondary, for Feed: (upstream output, the node's progress). A node's
# progress is its newest stamped output or its diagnostics (stamped with the newest sample it
# processed: they go on while the secondary aligns and publishes no navigation); None upstream is
# the feed itself. A hop's lag is its upstream's progress minus the node's: a node starved because
# its upstream has not output yet (a smoother filling after a restart) does not hold the feed.
PRIMARY_PROGRESS = ('/limu/imu/corrected', 'diag:primary_processing')
SECONDARY_PROGRESS = ('/limu/nav/fix', '/limu/nav/odometry', 'diag:secondary_processing')
PRIMARY_HOPS = ((None, PRIMARY_PROGRESS),)
CHAIN_HOPS = ((None, PRIMARY_PROGRESS), (('/limu/imu/corrected',), SECONDARY_PROGRESS))
# Longest wall wait without any progress of the chain before a feed or a drain gives up.
STALL_TIMEOUT_S = 90.0


def node_cmd(module: str, params: dict | None = None) -> list[str]:
    """Command line of ``limu_damping.nodes.<module>`` with ``-p name:=value`` overrides."""
    cmd = [sys.executable, '-m', f'limu_damping.nodes.{module}', '--ros-args']
    for k, v in (params or {}).items():
        if isinstance(v, bool):
            v = 'true' if v else 'false'
        cmd += ['-p', f'{k}:={v}']
    return cmd


def start(module: str, params: dict | None, env: dict, extra: list[str] | tuple = ()) -> subprocess.Popen:
    """Start a node process; stdout and stderr merged into one text pipe."""
    return subprocess.Popen(node_cmd(module, params) + list(extra), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def stop(proc: subprocess.Popen, sig=signal.SIGINT, timeout: float = 20.0) -> str:
    """End ``proc`` (SIGINT: clean; SIGKILL: crash; None: it has been signalled already) and
    return its output."""
    if sig is not None and proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.communicate(timeout=timeout)[0] or ''
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()[0] or ''


def stop_all(procs: dict) -> dict:
    """One SIGINT to every process of ``{name: Popen}`` (they shut down in parallel), then
    collect each one's log: ``{name: text}``.

    Exactly one: a second SIGINT that reaches a node after its clean shutdown has put back
    Python's default handler ends the process with -SIGINT, a forced stop, not a clean one.
    """
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    return {name: stop(p, sig=None) for name, p in procs.items()}


def stamp_ns(msg) -> int:
    """Header stamp of a message, int64 ns."""
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class NodeExited(AssertionError):
    """A node process ended while the test waited for it (its log is the message)."""


class Probe:
    """This process's context + node + executor; ``rec[topic]`` lists the messages received."""

    def __init__(self, name: str = 'probe'):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.ex = EventsExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.rec: dict[str, list] = {}
        self.subs: dict[str, object] = {}
        self.pubs: dict[str, object] = {}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- endpoints ----------------------------------------------------------------------------
    def subscribe(self, msg_type, topic: str, qos, callback=None, raw: bool = False) -> list:
        """Record ``topic`` into ``rec[topic]`` (and call ``callback(msg)`` if given); ``raw``:
        the CDR bytes instead of messages."""
        got = self.rec.setdefault(topic, [])
        cb = got.append if callback is None else (lambda m: (got.append(m), callback(m)))
        self.subs[topic] = self.node.create_subscription(msg_type, topic, cb, qos, raw=raw)
        return got

    def subscribe_diagnostics(self, qos=None) -> list:
        """Record /diagnostics into ``rec['/diagnostics']``, and each array also under
        ``rec['diag:<node>']`` for every node (status name before ':') it reports: a node stamps
        its diagnostics with the newest input sample it has processed, which makes them a measure
        of its progress that goes on while its other outputs pause (an alignment, a re-alignment)."""
        from diagnostic_msgs.msg import DiagnosticArray

        from limu_damping.nodes import common

        def by_node(m):
            if stamp_ns(m) > 0:
                for st in m.status:
                    self.rec.setdefault('diag:' + st.name.split(':')[0], []).append(m)
        return self.subscribe(DiagnosticArray, '/diagnostics', qos or common.stream_qos(1000),
                              by_node)

    def publisher(self, msg_type, topic: str, qos):
        pub = self.node.create_publisher(msg_type, topic, qos)
        self.pubs[topic] = pub
        return pub

    # -- spinning -----------------------------------------------------------------------------
    def spin(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.ex.spin_once(timeout_sec=min(0.05, max(t_end - time.monotonic(), 0.0)))

    def spin_until(self, cond, timeout: float, what: str = 'condition', procs=None) -> None:
        """Spin until ``cond()``; AssertionError naming ``what`` after ``timeout`` seconds, or
        :class:`NodeExited` with its log when one of ``procs`` (``{name: Popen}``) has ended."""
        t_end = time.monotonic() + timeout
        while not cond():
            self._check_alive(procs)
            if time.monotonic() > t_end:
                raise AssertionError(f'timed out after {timeout:g} s waiting for {what}')
            self.ex.spin_once(timeout_sec=0.05)

    @staticmethod
    def _check_alive(procs) -> None:
        for name, p in (procs or {}).items():
            if p.poll() is not None:
                raise NodeExited(f'{name} exited with {p.returncode}:\n{stop(p)[-3000:]}')

    # -- ready handshakes ---------------------------------------------------------------------
    def wait_matched(self, need: dict, procs=None, timeout: float = START_TIMEOUT_S) -> None:
        """Until each endpoint of ``need`` (``{topic or endpoint: n}``; a topic names our own
        publisher on it if we have one, else our subscription) has matched ``n`` remote endpoints:
        a publisher counts matched readers (``get_subscription_count``), a subscription matched
        writers (``get_publisher_count``). A writer delivers reliably to a reader it has matched
        (a sample waits in its history until the reader has matched it too), so a publisher that
        passed this loses nothing to discovery."""
        def endpoint(key):
            if isinstance(key, str):
                return self.pubs.get(key) or self.subs[key]
            return key

        def count(ep):
            return ep.get_subscription_count() if hasattr(ep, 'get_subscription_count') \
                else ep.get_publisher_count()
        eps = [(endpoint(k), n, k) for k, n in need.items()]
        self.spin_until(lambda: all(count(ep) >= n for ep, n, _ in eps), timeout,
                        'matched endpoints ' + ', '.join(
                            f'{getattr(ep, "topic_name", k)} >= {n} (now {count(ep)})'
                            for ep, n, k in eps), procs)

    def wait_node_outputs(self, diags: list, need: dict, procs=None,
                          timeout: float = START_TIMEOUT_S, hardware_id: str | None = None) -> None:
        """Until the /diagnostics recorded in ``diags`` show, for each ``{status name prefix:
        (key, n)}``, a status whose value ``key`` is >= n: the node's own count of the readers its
        output writer has matched (the handshake for a link between two nodes, which this process
        cannot observe on an endpoint of its own). ``hardware_id``: only the statuses of the nodes
        in that namespace (a node reports its namespace there)."""
        def ok(prefix, key, n):
            return any(int(v.get(key, -1)) >= n
                       for _, _, v in diag_values(diags[-40:], prefix, hardware_id))
        self.spin_until(lambda: all(ok(p, k, n) for p, (k, n) in need.items()), timeout,
                        'node outputs matched: ' + ', '.join(f'{p} {k} >= {n}'
                                                            for p, (k, n) in need.items()), procs)

    def wait_chain_ready(self, diags: list, procs=None, nav_topic: str = '/limu/nav/fix',
                         extra: dict | None = None) -> None:
        """Primary -> secondary fed by this probe: our IMU and GPS writers have matched the nodes'
        readers, our subscriptions of the corrected IMU and ``nav_topic`` (and ``extra``) their
        writers, and the nodes' own output writers their readers (the primary's: the secondary and
        this probe; the secondary's ``nav_topic``: this probe)."""
        key = {'/limu/nav/fix': 'fix_subscribers', '/limu/nav/odometry': 'odometry_subscribers'}
        self.wait_matched({'/limu/imu/raw': 1, '/limu/gps/fix': 1, '/limu/gps/vel': 1,
                           '/limu/imu/corrected': 1, nav_topic: 1, **(extra or {})}, procs)
        self.wait_node_outputs(diags, {'primary_processing': ('output_subscribers', 2),
                                       'secondary_processing': (key[nav_topic], 1)}, procs)

    # -- progress and draining ----------------------------------------------------------------
    def progress(self, nodes) -> int | None:
        """Data time the slowest of ``nodes`` has reached: each entry is a topic or a tuple of
        topics (``rec`` keys, e.g. ``('/limu/nav/odometry', 'diag:secondary_processing')``) whose
        newest header stamp is that node's progress; entries that have received nothing yet are
        left out (None before anything arrived)."""
        newest = []
        for group in nodes:
            stamps = [stamp_ns(self.rec[t][-1]) for t in ((group,) if isinstance(group, str)
                                                         else group) if self.rec.get(t)]
            if stamps:
                newest.append(max(stamps))
        return min(newest) if newest else None

    def drain(self, msgs: list, last_stamp_ns: int, timeout: float = STALL_TIMEOUT_S,
              then: float = 2.0, procs=None):
        """Spin until the newest of ``msgs`` (header-stamped) is ``last_stamp_ns`` -- a node under
        load may lag the feed by many seconds -- then ``then`` seconds more (downstream outputs)."""
        self.spin_until(lambda: bool(msgs) and stamp_ns(msgs[-1]) >= last_stamp_ns, timeout,
                        f'the message stamped {last_stamp_ns} ns', procs)
        self.spin(then)

    def drain_quiet(self, count=None, quiet_s: float = 2.0, timeout: float = STALL_TIMEOUT_S,
                    until=None) -> int:
        """Spin until ``count()`` (default: every message recorded) has not changed for ``quiet_s``
        seconds (or ``until()`` is true), at most ``timeout`` seconds in all; returns the count."""
        count = count or (lambda: sum(len(v) for v in self.rec.values()))
        last, quiet_since = count(), time.monotonic()
        t_end = time.monotonic() + timeout
        while (time.monotonic() - quiet_since < quiet_s and time.monotonic() < t_end
               and not (until and until())):
            self.ex.spin_once(timeout_sec=0.05)
            n = count()
            if n != last:
                last, quiet_since = n, time.monotonic()
        return last

    def wait_future(self, fut, timeout: float = 60.0):
        self.spin_until(fut.done, timeout, 'a service response')
        return fut.result()

    # -- graph --------------------------------------------------------------------------------
    def subscribers(self, topic: str) -> int:
        return len(self.node.get_subscriptions_info_by_topic(topic))

    def publishers(self, topic: str) -> int:
        return len(self.node.get_publishers_info_by_topic(topic))

    def endpoint_gids(self, topic: str, kind: str = 'sub') -> set:
        infos = (self.node.get_subscriptions_info_by_topic(topic) if kind == 'sub'
                 else self.node.get_publishers_info_by_topic(topic))
        return {bytes(i.endpoint_gid) for i in infos}

    def new_endpoint(self, topic: str, node_name: str, known: set, kind: str = 'sub') -> bool:
        """True when ``node_name`` has an endpoint on ``topic`` whose gid is not in ``known``."""
        infos = (self.node.get_subscriptions_info_by_topic(topic) if kind == 'sub'
                 else self.node.get_publishers_info_by_topic(topic))
        return any(i.node_name == node_name and bytes(i.endpoint_gid) not in known for i in infos)

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


class Feed:
    """Publishes ``items`` -- ``(t_ns, publisher, message or CDR bytes)`` in stamp order -- from
    ``probe`` at an acknowledged pace.

    ``hops`` (e.g. :data:`CHAIN_HOPS`): a message waits while any hop lags more than ``lead_s`` of
    data -- the first hop's node behind the message, a later node behind its upstream's output
    (before a node's first output: behind the first stamp sent). ``lead_s`` must stay well inside
    the nodes' input queues (10 000 IMU samples; 20 GPS messages) and above what a node holds back
    on purpose (smoother delay, ``imu_lag_s``). While held, the feed does not stop: it trickles at
    ``hold_pace`` (data s per wall s; None = stop), so that a node never sees its input go silent
    (the secondary flags ``imu_silent`` after 1 s wall). ``pace`` caps the speed on top; no ``hops``
    and no ``pace`` publish as fast as possible.
    """

    def __init__(self, probe: Probe, items, hops=(), lead_s: float = 3.0,
                 hold_pace: float | None = 1.0):
        self.probe = probe
        self.items = iter(items)
        self.hops = hops
        self.lead_ns = int(lead_s * 1e9)
        self.hold_pace = hold_pace
        self.next = next(self.items, None)
        self.count: dict = {}              # publisher -> messages sent
        self.t_first: int | None = None
        self.t_last: int | None = None     # stamp of the last message sent
        self.n_waits = 0

    def sent(self, pub) -> int:
        return self.count.get(pub, 0)

    @property
    def done(self) -> bool:
        return self.next is None

    def lags(self, t_ns: int) -> list[int]:
        """Data-time lag of every hop (ns) if the message stamped ``t_ns`` went out now."""
        out = []
        for upstream, node in self.hops:
            up = t_ns if upstream is None else self.probe.progress([upstream])
            if up is None:
                out.append(0)
                continue
            down = self.probe.progress([node])
            out.append(up - (self.t_first if down is None else down))
        return out

    def _gate(self, t_ns: int, procs) -> None:
        """Hold while a hop lags more than the lead; trickle at ``hold_pace`` meanwhile."""
        if max(self.lags(t_ns), default=0) <= self.lead_ns:
            return
        self.n_waits += 1
        t_hold = time.monotonic()
        trickle_at = t_hold + ((t_ns - self.t_last) * 1e-9 / self.hold_pace
                               if self.hold_pace and self.t_last is not None else float('inf'))
        last, t_news = self.lags(t_ns), t_hold
        while True:
            self.probe.ex.spin_once(timeout_sec=0.002)
            lags = self.lags(t_ns)
            if max(lags) <= self.lead_ns or time.monotonic() >= trickle_at:
                return
            if lags != last:
                last, t_news = lags, time.monotonic()
            elif time.monotonic() - t_news > STALL_TIMEOUT_S:
                raise AssertionError(
                    f'the chain made no progress for {STALL_TIMEOUT_S:g} s: lags '
                    f'{[round(v * 1e-9, 2) for v in lags]} s of data at {t_ns} ns '
                    f'(hops {self.hops})')
            Probe._check_alive(procs)

    def wait_caught_up(self, margin_s: float = 0.5, timeout: float = STALL_TIMEOUT_S,
                       procs=None) -> None:
        """Until every hop lags the last message sent by at most ``margin_s`` of data."""
        margin = int(margin_s * 1e9)
        self.probe.spin_until(lambda: max(self.lags(self.t_last), default=0) <= margin, timeout,
                              f'the chain to catch up with {self.t_last} ns', procs)

    def run(self, until=None, pace: float | None = None, gated: bool = True, procs=None) -> bool:
        """Publish until ``until(self)`` is true before the next message (or the end); returns
        whether messages remain. ``gated=False`` ignores the hops (data flows on while a node
        is down: a real-time window, ``pace`` then sets it)."""
        t0 = k0_t = None
        while self.next is not None and not (until and until(self)):
            t_ns, pub, msg = self.next
            if self.t_first is None:
                self.t_first = t_ns
            if gated and self.hops:
                self._gate(t_ns, procs)
            if pace:
                if t0 is None:
                    t0, k0_t = time.monotonic(), t_ns
                target = t0 + (t_ns - k0_t) * 1e-9 / pace
                if time.monotonic() - target > 0.25:   # fell behind (load): no catch-up burst
                    t0, k0_t = time.monotonic(), t_ns
                while time.monotonic() < target:
                    self.probe.ex.spin_once(timeout_sec=0.0005)
            pub.publish(msg)
            self.count[pub] = self.count.get(pub, 0) + 1
            self.t_last = t_ns
            self.next = next(self.items, None)
            if not pace:
                self.probe.ex.spin_once(timeout_sec=0.0)
        return self.next is not None


def imu_gps_items(probe: Probe, t_ns, omega_b, f_b, gps=None, imu_qos=None):
    """``(t_ns, publisher, message)`` of an IMU stream (rates, /limu/imu/raw) and, if ``gps`` (the
    simulator's GPS record) is given, its fixes and velocities (/limu/gps/fix, /limu/gps/vel), each just after
    the IMU sample of its stamp (as a receiver delivers them). Creates the publishers on ``probe``."""
    from geometry_msgs.msg import TwistWithCovarianceStamped
    from sensor_msgs.msg import Imu, NavSatFix

    from limu_damping.nodes import common
    pub = probe.publisher(Imu, '/limu/imu/raw', imu_qos or common.stream_qos(10000))
    if gps is not None:
        pub_fix = probe.publisher(NavSatFix, '/limu/gps/fix', common.low_rate_qos())
        pub_vel = probe.publisher(TwistWithCovarianceStamped, '/limu/gps/vel', common.low_rate_qos())

    def items():
        j = 0
        for k in range(len(t_ns)):
            t = int(t_ns[k])
            yield t, pub, common.imu_msg(t, omega_b[k], f_b[k])
            while gps is not None and j < gps.t_ns.size and gps.t_ns[j] <= t:
                tg = int(gps.t_ns[j])
                yield tg, pub_fix, common.navsatfix_msg(tg, gps.lla[j], gps.sigma_pos_enu[j])
                yield tg, pub_vel, common.twist_cov_msg(tg, gps.vel_n[j], gps.sigma_vel[j])
                j += 1
    return items()


def diag_values(msgs, name_prefix: str, hardware_id: str | None = None
                ) -> list[tuple[int, str, dict]]:
    """``(level, message, {key: value})`` of every DiagnosticStatus whose name starts so (and whose
    ``hardware_id``, the reporting node's namespace, is ``hardware_id`` when given)."""
    out = []
    for m in msgs:
        for st in m.status:
            if st.name.startswith(name_prefix) and hardware_id in (None, st.hardware_id):
                level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
                out.append((level, st.message, {kv.key: kv.value for kv in st.values}))
    return out
