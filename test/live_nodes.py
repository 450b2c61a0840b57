"""Helpers for tests that run the nodes as OS processes over DDS (not a test module itself).

A :class:`Probe` is this process's own rclpy context and node (publishers feeding the nodes,
subscriptions recording what they publish) spun by an EventsExecutor; :func:`start` launches a node
module with ``-p`` overrides; :func:`stop` ends it with SIGINT and returns its log.
"""
from __future__ import annotations

import signal
import subprocess
import sys
import time

import rclpy
from rclpy.experimental import EventsExecutor


def node_cmd(module: str, params: dict | None = None) -> list[str]:
    """Command line of ``limu_damping.nodes.<module>`` with ``-p name:=value`` overrides."""
    cmd = [sys.executable, '-m', f'limu_damping.nodes.{module}', '--ros-args']
    for k, v in (params or {}).items():
        if isinstance(v, bool):
            v = 'true' if v else 'false'
        cmd += ['-p', f'{k}:={v}']
    return cmd


def start(module: str, params: dict | None, env: dict) -> subprocess.Popen:
    """Start a node process; stdout and stderr merged into one text pipe."""
    return subprocess.Popen(node_cmd(module, params), env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def stop(proc: subprocess.Popen, sig=signal.SIGINT, timeout: float = 20.0) -> str:
    """End ``proc`` (SIGINT: clean; SIGKILL: crash) and return its output."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.communicate(timeout=timeout)[0] or ''
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()[0] or ''


class Probe:
    """This process's context + node + executor; ``rec[topic]`` lists the messages received."""

    def __init__(self, name: str = 'probe'):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.ex = EventsExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.rec: dict[str, list] = {}

    def subscribe(self, msg_type, topic: str, qos) -> list:
        got = self.rec.setdefault(topic, [])
        self.node.create_subscription(msg_type, topic, got.append, qos)
        return got

    def spin(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.ex.spin_once(timeout_sec=min(0.05, max(t_end - time.monotonic(), 0.0)))

    def spin_until(self, cond, timeout: float, what: str = 'condition') -> None:
        """Spin until ``cond()``; AssertionError naming ``what`` after ``timeout`` seconds."""
        t_end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > t_end:
                raise AssertionError(f'timed out after {timeout} s waiting for {what}')
            self.ex.spin_once(timeout_sec=0.05)

    def drain(self, msgs: list, last_stamp_ns: int, timeout: float = 60.0, then: float = 2.0):
        """Spin until the newest of ``msgs`` (header-stamped) is ``last_stamp_ns`` -- a node under
        load may lag the feed by seconds -- then ``then`` seconds more (downstream outputs)."""
        def stamp(m):
            return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        self.spin_until(lambda: bool(msgs) and stamp(msgs[-1]) >= last_stamp_ns, timeout,
                        f'the message stamped {last_stamp_ns} ns')
        self.spin(then)

    def wait_future(self, fut, timeout: float = 30.0):
        self.spin_until(fut.done, timeout, 'a service response')
        return fut.result()

    def subscribers(self, topic: str) -> int:
        return len(self.node.get_subscriptions_info_by_topic(topic))

    def publishers(self, topic: str) -> int:
        return len(self.node.get_publishers_info_by_topic(topic))

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def diag_values(msgs, name_prefix: str) -> list[tuple[int, str, dict]]:
    """``(level, message, {key: value})`` of every DiagnosticStatus whose name starts so."""
    out = []
    for m in msgs:
        for st in m.status:
            if st.name.startswith(name_prefix):
                level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
                out.append((level, st.message, {kv.key: kv.value for kv in st.values}))
    return out
