"""``limu-damping run``: the live pipeline composed in ONE process, over real topics.

Manual composition: the simulator, the primary and the secondary node (each when its module
imports; the output says which ones are missing) and, with ``--record``, the recorder node, all in
one rclpy context. They talk over ordinary DDS topics, exactly as separate processes would; only
the process is shared. Two ways to spin them (``--executor``):

* ``events`` (default): one ``rclpy.experimental.EventsExecutor`` for every node, one thread;
* ``threads``: one SingleThreadedExecutor and one thread per node (several EventsExecutors in one
  context never ran the simulator's timer here). Measured on this loaded 2-core machine
  (simulator + primary + recorder, 5 s): ``threads`` lost 2951 of 5000 raw samples at the recorder
  and 355 corrected ones, ``events`` none of 10000 -- the GIL serialises the Python callbacks, so
  more threads only add contention. Kept for comparison, not for use.

Start-up: every node but the simulator is spun until each publisher has matched the subscriptions
of the composed nodes on its topic; only then is the simulator added, so the first sample already
reaches the recorder (volatile QoS would otherwise lose what precedes discovery). The run ends when
the simulator has published its ``duration_s``; the others get ``--drain`` seconds for the tail,
the bag is closed and a summary is printed: messages per topic published by the composed nodes,
received by the recorder and the difference (drops).

Parameters: ``--params FILE ...`` are ROS 2 parameter files given to the whole context (each node
takes its own section, by node name); ``--scenario/--duration/--seed/--real-time-factor`` override
the simulator's values.
"""
from __future__ import annotations

import argparse
import importlib
import threading
import time
from pathlib import Path
from typing import Any

#: Optional nodes, in data-flow order: (label, module).
OPTIONAL_NODES = (('primary', 'limu_damping.nodes.primary_processing'),
                  ('secondary', 'limu_damping.nodes.secondary_processing'))
DEFAULT_DURATION_S = 60.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Command-line arguments of ``run``."""
    p.add_argument('--scenario', choices=('static', 'turntable', 'vehicle'),
                   help='trajectory (default: from the parameter files, else static)')
    p.add_argument('--duration', type=float, metavar='S',
                   help=f'simulated duration, s (default {DEFAULT_DURATION_S:g} unless a '
                        '--params file sets duration_s)')
    p.add_argument('--seed', type=int, help='seed of every random source')
    p.add_argument('--real-time-factor', type=float, metavar='F',
                   help='simulated seconds per wall second (default 1)')
    p.add_argument('--record', type=Path, metavar='DIR', help='record every topic to this bag')
    p.add_argument('--overwrite', action='store_true', help='replace an existing --record bag')
    p.add_argument('--params', type=Path, nargs='+', default=[], metavar='FILE',
                   help='ROS 2 parameter files (sections per node name)')
    p.add_argument('--executor', choices=('events', 'threads'), default='events',
                   help='one EventsExecutor for all nodes, or one per node in its own thread')
    p.add_argument('--drain', type=float, default=1.0, metavar='S',
                   help='wall seconds left to the other nodes after the simulator ends')
    p.add_argument('--no-primary', action='store_true', help='do not compose the primary node')
    p.add_argument('--no-secondary', action='store_true', help='do not compose the secondary node')
    p.add_argument('--sensor-profile', metavar='NAME',
                   help='sensor profile for every node (config/profiles/: navigation_rlg, tactical_fog, '
                        'industrial_mems, consumer_mems, or a profile file); explicit parameters '
                        'override it')


def node_class(module) -> type | None:
    """The rclpy Node subclass a node module defines (``NODE_CLASS`` if it names one)."""
    from rclpy.node import Node

    cls = getattr(module, 'NODE_CLASS', None)
    if isinstance(cls, type) and issubclass(cls, Node):
        return cls
    for value in vars(module).values():
        if (isinstance(value, type) and issubclass(value, Node) and value is not Node
                and value.__module__ == module.__name__):
            return value
    return None


def load_optional(module_name: str) -> tuple[type | None, str]:
    """(Node class, '') or (None, why it is not available)."""
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        return None, f'{type(exc).__name__}: {exc}'
    cls = node_class(module)
    return (cls, '') if cls is not None else (None, f'{module_name} defines no Node subclass')


def count_publications(node) -> dict[str, int]:
    """Wrap every publisher of ``node`` so that it counts its messages per topic; returns the dict.

    A wrapper on the instance (rclpy publishers have no ``__slots__``): the node code is unchanged.
    """
    counts: dict[str, int] = {}
    for pub in node.publishers:
        topic = pub.topic_name
        counts.setdefault(topic, 0)
        if topic in ('/rosout', '/parameter_events'):
            continue

        def counted(msg, _publish=pub.publish, _topic=topic):
            _publish(msg)
            counts[_topic] += 1
        pub.publish = counted
    return counts


def published_types(nodes) -> dict[str, str]:
    """Topic -> ``pkg/msg/Name`` of every topic the ``nodes`` publish, plus the package table, by
    their live names (the bag table's names as the first node resolves them).

    What the recorder records: the whole pipeline, also topics a node adds beyond
    :data:`limu_damping.io.bag.TOPICS` (ROS' own /rosout and /parameter_events excepted).
    """
    from limu_damping.io.bag import TOPICS
    from limu_damping.params.topics import relative_name

    types = {nodes[0].resolve_topic_name(relative_name(t)): msgtype for t, msgtype in TOPICS.items()}
    for n in nodes:
        for pub in n.publishers:
            if pub.topic_name in ('/rosout', '/parameter_events'):
                continue
            cls = pub.msg_type
            types.setdefault(pub.topic_name, f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}")
    return types


def _simulator_overrides(args: argparse.Namespace) -> list:
    from rclpy.parameter import Parameter

    from limu_damping.params.spec import load_yaml_params

    values: dict[str, Any] = {}
    from_files = {k for f in args.params for k in load_yaml_params(f, 'rlg_simulator')}
    duration = args.duration
    if duration is None and 'duration_s' not in from_files:
        duration = DEFAULT_DURATION_S
    if 'min_subscribers' not in from_files:
        # the composed nodes' own subscriptions are waited for before the simulator spins
        # (_wait_matched); none besides them are expected
        values['min_subscribers'] = 0
    for name, value in (('sensor_profile', args.sensor_profile),
                        ('scenario', args.scenario), ('duration_s', duration),
                        ('seed', args.seed), ('real_time_factor', args.real_time_factor)):
        if value is not None:
            values[name] = float(value) if name in ('duration_s', 'real_time_factor') else value
    return [Parameter(k, value=v) for k, v in values.items()]


def _wait_matched(nodes, timeout_s: float) -> list[str]:
    """Wait until each publisher of ``nodes`` matched the local subscriptions on its topic.

    Nothing is spun meanwhile (discovery runs in the DDS threads): no timer of a node fires, so
    nothing is published before the recorder can hear it.

    Returns the topics still short of subscribers at the timeout (empty when all matched).
    """
    local: dict[str, int] = {}
    for n in nodes:
        for sub in n.subscriptions:
            local[sub.topic_name] = local.get(sub.topic_name, 0) + 1
    pubs = [p for n in nodes for p in n.publishers if p.topic_name in local]
    t_end = time.monotonic() + timeout_s
    while True:
        short = [p.topic_name for p in pubs if p.get_subscription_count() < local[p.topic_name]]
        if not short or time.monotonic() > t_end:
            return short
        time.sleep(0.02)


def run(args: argparse.Namespace) -> int:
    """Compose, run to the simulator's end, print the summary; exit 0 (2 on a bad parameter, 4 when a
    composed processing node published nothing, with the reason)."""
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from limu_damping.nodes.common import init_ros, stop_signals
    from limu_damping.nodes.rlg_simulator import RlgSimulator
    from limu_damping.params.files import check_sections_known
    from limu_damping.params.spec import ParameterError

    ros_args = ['limu-damping']
    if args.params:
        ros_args += ['--ros-args'] + [a for f in args.params for a in ('--params-file', str(f))]
    ctx = rclpy.Context()
    # Our own handlers only set a flag (nodes.common.stop_signals): rclpy's would raise
    # KeyboardInterrupt inside whichever callback runs, mid-publish or mid-write of the bag.
    for params_file in init_ros(ros_args, context=ctx, signal_handler_options=SignalHandlerOptions.NO):
        check_sections_known(params_file)
    with stop_signals() as stop:
        nodes: list = []
        executors: list = []
        recorder = None
        interrupted = False
        try:
            try:
                sim = RlgSimulator(context=ctx, parameter_overrides=_simulator_overrides(args))
                nodes.append(sim)
                skipped = {'primary': args.no_primary, 'secondary': args.no_secondary}
                for label, module_name in OPTIONAL_NODES:
                    if skipped[label]:
                        print(f'{label}: not composed (--no-{label})')
                        continue
                    cls, why = load_optional(module_name)
                    if cls is None:
                        print(f'{label}: not available yet ({why}); running without it')
                        continue
                    nodes.append(cls(context=ctx, parameter_overrides=[
                        Parameter('sensor_profile', value=args.sensor_profile)]
                        if args.sensor_profile else []))
                    print(f'{label}: {cls.__name__} composed')
                if args.record is not None:
                    from limu_damping.nodes.recorder import Recorder
                    types = published_types(nodes)
                    recorder = Recorder(topic_types=types, context=ctx, parameter_overrides=[
                        Parameter('bag', value=str(args.record)),
                        Parameter('overwrite', value=bool(args.overwrite)),
                        Parameter('topics', value=' '.join(types))])
                    nodes.append(recorder)
            except ParameterError as exc:
                print(f'limu-damping run: error: {exc}', file=sys.stderr, flush=True)
                return 2
            published = {n.get_name(): count_publications(n) for n in nodes if n is not recorder}
            others = [n for n in nodes if n is not sim]
            if args.executor == 'events':
                ex = EventsExecutor(context=ctx)
                executors.append(ex)
                for n in others:
                    ex.add_node(n)
                short = _wait_matched(nodes, 10.0)
                ex.add_node(sim)
            else:
                short = _wait_matched(nodes, 10.0) if others else []
                from rclpy.executors import SingleThreadedExecutor
                for n in nodes:
                    # Several EventsExecutors in one context were seen to never run the simulator's
                    # timer here (hung at 60 % CPU): a SingleThreadedExecutor per node instead.
                    e = SingleThreadedExecutor(context=ctx)
                    e.add_node(n)
                    executors.append(e)
            if short:
                print(f'warning: no full match on {sorted(set(short))} after 10 s; starting anyway')
            t_start = time.monotonic()
            try:
                if args.executor == 'events':
                    while rclpy.ok(context=ctx) and not sim.done.done() and not stop:
                        ex.spin_until_future_complete(sim.done, timeout_sec=0.1)
                    t_end = time.monotonic() + args.drain
                    while time.monotonic() < t_end and not stop:
                        ex.spin_once(timeout_sec=0.05)
                else:
                    threads = [threading.Thread(target=e.spin, daemon=True) for e in executors]
                    for t in threads:
                        t.start()
                    while not sim.done.done() and not stop:
                        time.sleep(0.05)
                    time.sleep(0.0 if stop else args.drain)
            except (KeyboardInterrupt, ExternalShutdownException):
                stop.append(True)
            interrupted = bool(stop)
            wall_s = time.monotonic() - t_start
            if recorder is not None:
                recorder.close()
            for e in executors:
                e.shutdown(timeout_sec=2.0)
            print(summary(published, recorder, wall_s, sim, interrupted))
            if interrupted:
                return 130                      # stopped by a signal, bag closed cleanly
            silent = silent_levels(nodes, published)
            if silent:
                from limu_damping.params.exit_codes import NO_OUTPUT
                print('limu-damping run: error: ' + '; '.join(silent), file=sys.stderr, flush=True)
                return NO_OUTPUT
            return 0
        finally:
            for n in nodes:
                n.destroy_node()
            rclpy.try_shutdown(context=ctx)


def silent_levels(nodes, published: dict[str, dict[str, int]]) -> list[str]:
    """Why each composed processing node published nothing (exit code 4), from its own state."""
    from limu_damping.offline.outcome import primary_silence, secondary_silence
    out = []
    for n in nodes:
        counts = published.get(n.get_name(), {})
        if n.get_name() == 'primary_processing' and not counts.get('/limu/imu/corrected'):
            out.append(primary_silence(n.n_in))
        elif n.get_name() == 'secondary_processing' and not any(
                counts.get(t) for t in ('/limu/nav/odometry', '/limu/nav/fix')):
            span = n.imu_span_s()
            out.append(secondary_silence(n.proc.diagnostics(), span, n.params.values,
                                         n.gps_check.counts))
    return out


def summary(published: dict[str, dict[str, int]], recorder, wall_s: float, sim,
            interrupted: bool) -> str:
    """Text table: per topic, messages published by the composed nodes, received, drops."""
    total: dict[str, int] = {}
    for counts in published.values():
        for topic, n in counts.items():
            if topic not in ('/rosout', '/parameter_events'):
                total[topic] = total.get(topic, 0) + n
    received = recorder.received if recorder is not None else {}
    lines = [f"{'interrupted' if interrupted else 'finished'}: {sim.sim.duration_s:g} s simulated "
             f'in {wall_s:.1f} s wall', f"{'topic':32s} {'published':>10s} {'recorded':>10s} "
             f"{'drops':>6s}"]
    for topic in sorted(set(total) | {n for n in received if received[n]}):
        pub = total.get(topic)
        rec = received.get(topic) if recorder is not None else None
        drops = '' if pub is None or rec is None else str(pub - rec)
        lines.append(f"{topic:32s} {'' if pub is None else pub:>10} "
                     f"{'' if rec is None else rec:>10} {drops:>6s}")
    if recorder is not None:
        lines.append(f"bag: {recorder.params['bag']}")
    return '\n'.join(lines)
