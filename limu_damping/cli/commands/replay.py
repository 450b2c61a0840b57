"""``limu-damping replay BAG``: publish a recorded bag onto live topics (the ``bag_replay`` node).

The flags map one to one onto the node's parameters
(:data:`limu_damping.nodes.bag_replay.REPLAY_SPECS`); anything after ``--ros-args`` is passed to
rclpy as it is (e.g. ``-p qos_depth:=5000``). ``--rate 0`` plays as fast as the chain downstream
sustains without loss (flow control, see :mod:`limu_damping.nodes.bag_replay`). Ends when the bag
is played (or after ``--loops`` passes with ``--loop``; Ctrl-C stops an endless loop) and prints the
messages published per topic. The topics are published in the replayer's namespace (``/limu``;
``--ros-args -r __ns:=/robot1`` moves them: ``/limu/imu/raw`` of the bag plays as
``/robot1/imu/raw``, ``/gps/fix`` as ``/robot1/gps/fix``).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Command-line arguments of ``replay``."""
    p.add_argument('bag', type=Path, help='rosbag2 bag directory')
    p.add_argument('--rate', type=float, default=1.0, metavar='R',
                   help='rate factor: bag seconds per wall second (0 = as fast as subscribers '
                        'accept; default 1)')
    p.add_argument('--loop', action='store_true',
                   help='play again from the start after the end (time jumps backwards)')
    p.add_argument('--loops', type=int, default=0, metavar='N',
                   help='with --loop: stop after N passes (default 0 = until Ctrl-C)')
    p.add_argument('--topics', nargs='+', metavar='T', default=[],
                   help='replay only these topics (default: all)')
    p.add_argument('--remap', nargs='+', metavar='FROM:=TO', default=[],
                   help='publish topic FROM (as in the bag) under the name TO (relative: in the '
                        "replayer's namespace)")
    p.add_argument('--bag-namespace', metavar='NS',
                   help="namespace of the package's topics in the bag (default /limu): NS/X plays "
                        "as X in the replayer's namespace")
    p.add_argument('--no-clock', action='store_true', help='do not publish /clock')
    p.add_argument('--qos-depth', type=int, metavar='N', help='RELIABLE history depth (>= 100)')
    p.add_argument('--min-subscribers', '--wait-for-subscribers', dest='min_subscribers', type=int,
                   metavar='N', help='subscribers each Imu topic needs before playback starts '
                                     '(default 1; 0 = do not wait)')
    p.add_argument('--wait-topics', nargs='+', metavar='T', default=[],
                   help='topics that each need those subscribers (default: the Imu topics)')
    p.add_argument('--wait-timeout', type=float, metavar='S',
                   help='longest wait for them, s, then start anyway (default 0: no limit)')
    p.add_argument('--flow', choices=('auto', 'on', 'off'), default=None,
                   help='hold the playback to the progress of the chain (flow_topics, default '
                        'drift and nav/odometry in the namespace): lossless through primary -> '
                        'secondary at any rate; auto (default) = on at --rate 0 only')
    p.add_argument('--flow-window', type=float, metavar='S',
                   help='largest lead of the playback over the chain, bag s (default 3)')
    p.add_argument('--ros-args', dest='ros_args', nargs=argparse.REMAINDER, default=None,
                   help='further rclpy arguments (-p name:=value ...)')


def overrides_from_args(args: argparse.Namespace) -> list:
    """Rclpy ``Parameter`` overrides of the ``bag_replay`` node from the parsed flags."""
    from rclpy.parameter import Parameter

    values = {'bag': str(args.bag), 'rate': float(args.rate), 'loop': bool(args.loop),
              'loops': int(args.loops), 'topics': ' '.join(args.topics),
              'remap': ' '.join(args.remap), 'clock': not args.no_clock}
    optional = {'qos_depth': args.qos_depth, 'min_subscribers': args.min_subscribers,
                'bag_namespace': args.bag_namespace,
                'wait_topics': ' '.join(args.wait_topics) or None,
                'wait_timeout_s': None if args.wait_timeout is None else float(args.wait_timeout),
                'flow_control': args.flow,
                'flow_window_s': None if args.flow_window is None else float(args.flow_window)}
    values.update({k: v for k, v in optional.items() if v is not None})
    return [Parameter(name, value=value) for name, value in values.items()]


def run(args: argparse.Namespace) -> int:
    """Play the bag; exit code 0, or 2 with one line on stderr for a bag it cannot read."""
    from limu_damping.nodes import bag_replay

    ros_args = [sys.argv[0]] + (['--ros-args'] + args.ros_args if args.ros_args else [])
    return bag_replay.main(ros_args, parameter_overrides=overrides_from_args(args))
