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

NODE_NAME = 'recorder'

RECORDER_SPECS = (
    ParamSpec('bag', '', 'Output bag directory (must not exist unless overwrite).'),
    ParamSpec('overwrite', False, 'Replace an existing bag directory.'),
    ParamSpec('topics', '', 'Topics to record, comma or space separated; empty = every topic '
              'of the package topic table.'),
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
        Topic -> message type for topics outside :data:`TOPICS` (or remapped names).
    **node_kwargs
        Passed to :class:`rclpy.node.Node` (``parameter_overrides``, ``context`` ...).

    Attributes
    ----------
    received : dict
        Topic -> messages written.
    """

    def __init__(self, topic_types: dict[str, str] | None = None, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.params = common.NodeParams(self, RECORDER_SPECS)
        p = self.params.values
        if not p['bag']:
            raise ParameterError("parameter 'bag' is empty: give the output bag directory")
        types = dict(TOPICS)
        types.update(topic_types or {})
        topics = parse_topics(p['topics']) or list(TOPICS)
        unknown = [t for t in topics if t not in types or message_class(types[t]) is None]
        if unknown:
            raise ParameterError(f"parameter 'topics': no known message type for {unknown[0]!r}")
        from limu_damping.io.bag import BagError
        try:
            self.writer = BagWriter(p['bag'], overwrite=p['overwrite']).open()
        except BagError as exc:
            raise ParameterError(f"parameter 'bag': {exc}") from None
        self._header_time = p['log_time'] == 'header'
        self.received: dict[str, int] = dict.fromkeys(topics, 0)
        self.closed = False
        # KEEP_ALL: a full reader history stops acknowledging (throttling a KEEP_ALL writer)
        # instead of overwriting unread samples, so the recorder itself never drops one.
        qos = common.lossless_qos(p['qos_depth'])
        for topic in topics:
            self.writer.connection(topic, types[topic])
            self.create_subscription(message_class(types[topic]), topic, self._callback(topic),
                                     qos, raw=True)
        self.get_logger().info(f"recording {len(topics)} topics to {p['bag']}")

    def _callback(self, topic: str):
        write, counts, clock = self.writer.write_raw, self.received, self.get_clock()

        def on_message(data: bytes) -> None:
            if self.closed:
                return
            t_ns = stamp_from_cdr(data) if self._header_time else None
            if t_ns is None:
                t_ns = clock.now().nanoseconds
            write(topic, t_ns, data)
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
