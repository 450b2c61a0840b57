"""``limu-damping simulate``: simulate a scenario offline and write a rosbag2 (MCAP) bag
(:func:`limu_damping.offline.simulate.write_bag`).

Parameters: ``config/simulator.yaml`` defaults, then ``--params FILE`` (a ROS 2 parameter file for
``rlg_simulator``), then ``--scenario/--duration/--seed``. Every value is validated against
``SIMULATOR_SPECS``; the values used are stored in the bag's metadata.yaml ``custom_data``.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from limu_damping.offline.simulate import resolve_simulator_values, write_bag
from limu_damping.params.spec import ParameterError

__all__ = ['add_arguments', 'simulator_values', 'resolve_simulator_values', 'write_bag', 'run']


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Command-line arguments of ``simulate``."""
    p.add_argument('--scenario', choices=('static', 'turntable', 'vehicle'),
                   help='trajectory (default: from the parameter files, else static)')
    p.add_argument('--duration', type=float, metavar='SECONDS', help='simulated duration, s')
    p.add_argument('--seed', type=int, help='seed of every random source')
    p.add_argument('--sensor-profile', metavar='NAME',
                   help='sensor profile for every node (config/profiles/: navigation_rlg, tactical_fog, '
                        'industrial_mems, consumer_mems, or a profile file); explicit parameters '
                        'override it; it sets the IMU rate and error model')
    p.add_argument('--out', required=True, type=Path, metavar='DIR', help='output bag directory')
    p.add_argument('--params', type=Path, metavar='FILE',
                   help='ROS 2 parameter file (rlg_simulator: ros__parameters: ...)')
    p.add_argument('--overwrite', action='store_true', help='replace an existing output bag')
    p.add_argument('--chunk-s', type=float, default=10.0, metavar='SECONDS',
                   help='simulated seconds generated and written per step (memory vs overhead)')
    p.add_argument('--compress', action='store_true',
                   help='zstd-compress the MCAP chunks (smaller bag, slower writing)')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')


def simulator_values(args: argparse.Namespace) -> dict:
    """Validated SIMULATOR_SPECS values from the YAML defaults, ``--params`` and the flags."""
    flags = {}
    for flag, name in (('sensor_profile', 'sensor_profile'), ('scenario', 'scenario'),
                       ('duration', 'duration_s'), ('seed', 'seed')):
        value = getattr(args, flag)
        if value is not None:
            flags[name] = value
    return resolve_simulator_values(flags, params_file=args.params)


def run(args: argparse.Namespace) -> int:
    """Entry point of ``limu-damping simulate``."""
    if args.chunk_s <= 0:
        raise ParameterError('--chunk-s must be > 0')
    values = simulator_values(args)
    counts = write_bag(values, args.out, overwrite=args.overwrite, chunk_s=args.chunk_s,
                       progress=not args.no_progress, compress=args.compress)
    total = sum(counts.values())
    print(f'wrote {args.out} ({values["scenario"]}, {values["duration_s"]:g} s, seed '
          f'{values["seed"]}): {total} messages on {len(counts)} topics')
    return 0
