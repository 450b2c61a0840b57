"""``Recorder`` node: write live topics to a rosbag2 (MCAP) bag through :class:`BagWriter`.

Raw (serialized) subscriptions: the CDR bytes go to the bag untouched, with no deserialization, so a
1 kHz Imu stream costs one callback and one ``write_raw`` per message. Writing happens in the
callback (the executor is single-threaded for this node, and :class:`BagWriter` is not
thread-safe); MCAP chunks are buffered in memory and flushed by the writer.

Log time (``log_time``): ``header`` (default) stores each message at its header stamp -- every type
of :data:`limu_damping.io.bag.TOPICS` starts with a ``builtin_interfaces/Time`` (header stamp or
Clock), read straight from the CDR bytes -- so the bag has the layout ``limu-damping simulate``
writes (bag time = simulated time) and ``ros2 bag play`` keeps the simulated timing. ``receive``
stores the node clock at reception (sim time under ``use_sim_time``), as ``ros2 bag record`` does.
Messages shorter than a header fall back to the receive time.

Names: a topic is subscribed as ``topics`` names it (relative: in the recorder's namespace,
``/limu`` by default) and written under the package's bag layout, so a bag recorded from any
namespace reads as ``limu-damping simulate``'s: ``<namespace>/X`` is written as ``/limu/X``
(``/gps/fix`` and ``/gps/vel`` at the root; :func:`limu_damping.params.topics.bag_name`), other
names -- and every name of a recorder in the root namespace -- as they are.

The bag is finalized (MCAP summary, ``metadata.yaml``) by :meth:`Recorder.close`, which
``destroy_node`` calls, so a run stopped by SIGINT leaves a readable bag.
"""
from __future__ import annotations

import sys

from rclpy.node import Node

from limu_damping.io.bag import TOPICS, BagWriter
from limu_damping.nodes import common
from limu_damping.nodes.bag_replay import message_class, parse_topics, stamp_from_cdr
from limu_damping.params.spec import ParameterError, ParamSpec
from limu_damping.params.topics import bag_name, in_namespace, relative_name

NODE_NAME = 'recorder'

RECORDER_SPECS = (
    ParamSpec('bag', '', 'Output bag directory (must not exist unless overwrite).'),
    ParamSpec('overwrite', False, 'Replace an existing bag directory.'),
    ParamSpec('topics', '', 'Topics to record, comma or space separated (relative = in the '
              "namespace of the node); empty = every topic of the package's bag layout."),
    ParamSpec('log_time', 'header', 'Bag time of a message: its header stamp or its receive time.',
              choices=('header', 'receive')),
    ParamSpec('qos_depth', 1000, 'Resource depth of the RELIABLE + KEEP_ALL subscriptions.',
              low=100, high=1000000),
)


class Recorder(Node):
    """Subscribe to topics with raw subscriptions and write them to an MCAP bag.

    Parameters
    ----------
    topic_types : dict, optional
        Topic (as ``topics`` names it, or its bag name) -> message type for topics outside
        :data:`TOPICS`.
    **node_kwargs
        Passed to :class:`rclpy.node.Node` (``parameter_overrides``, ``context`` ...).

    Attributes
    ----------
    received : dict
        Topic (fully qualified live name) -> messages written.
    bag_names : dict
        Topic (fully qualified live name) -> its name in the bag.
    """

    def __init__(self, topic_types: dict[str, str] | None = None, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **common.in_default_namespace(node_kwargs))
        self.params = common.NodeParams(self, RECORDER_SPECS)
        p = self.params.values
        if not p['bag']:
            raise ParameterError("parameter 'bag' is empty: give the output bag directory")
        types = dict(TOPICS)
        types.update(topic_types or {})
        given = parse_topics(p['topics']) or [relative_name(t) for t in TOPICS]
        for t in given:
            common.checked_topics(self, {'topics': t}, ('topics',))
        live = {t: self.resolve_topic_name(t) for t in given}
        self.bag_names = {live[t]: bag_name(in_namespace(live[t], self.get_namespace()))
                          for t in given}
        msgtype = {t: types.get(t) or types.get(live[t]) or types.get(self.bag_names[live[t]])
                   for t in given}
        unknown = [t for t in given if msgtype[t] is None or message_class(msgtype[t]) is None]
        if unknown:
            raise ParameterError(f"parameter 'topics': no known message type for {unknown[0]!r}")
        from limu_damping.io.bag import BagError
        try:
            self.writer = BagWriter(p['bag'], overwrite=p['overwrite']).open()
        except BagError as exc:
            raise ParameterError(f"parameter 'bag': {exc}") from None
        self._header_time = p['log_time'] == 'header'
        self.received: dict[str, int] = dict.fromkeys(self.bag_names, 0)
        self.closed = False
        # KEEP_ALL: a full reader history stops acknowledging (throttling a KEEP_ALL writer)
        # instead of overwriting unread samples, so the recorder itself never drops one.
        qos = common.lossless_qos(p['qos_depth'])
        for t in given:
            self.writer.connection(self.bag_names[live[t]], msgtype[t])
            self.create_subscription(message_class(msgtype[t]), t,
                                     self._callback(live[t], self.bag_names[live[t]]), qos,
                                     raw=True)
        self.get_logger().info(f"recording {len(given)} topics to {p['bag']}: " + ', '.join(
            f'{t} -> {b}' if t != b else t for t, b in self.bag_names.items()))

    def _callback(self, topic: str, recorded: str):
        write, counts, clock = self.writer.write_raw, self.received, self.get_clock()

        def on_message(data: bytes) -> None:
            if self.closed:
                return
            t_ns = stamp_from_cdr(data) if self._header_time else None
            if t_ns is None:
                t_ns = clock.now().nanoseconds
            write(recorded, t_ns, data)
            counts[topic] += 1
        return on_message

    def close(self) -> None:
        """Finalize the bag (idempotent). Later messages are ignored."""
        if not self.closed:
            self.closed = True
            self.writer.close()
            self.get_logger().info('bag closed: ' + ', '.join(
                f'{t} {n}' for t, n in self.received.items() if n))

    def destroy_node(self) -> None:
        """Close the bag, then the node."""
        self.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the recorder alone (``python -m limu_damping.nodes.recorder --ros-args -p bag:=DIR``);
    Ctrl-C closes the bag."""
    def recorder():
        return Recorder()
    return common.run_node(recorder, args)


if __name__ == '__main__':
    sys.exit(main())
