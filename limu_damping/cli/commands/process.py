"""``limu-damping process BAG --out DIR``: the processing levels over a bag, written to a new bag."""
from __future__ import annotations

import json


def add_arguments(p):
    p.add_argument('bag', help='input rosbag2 folder (raw IMU, GPS, optionally truth)')
    p.add_argument('--out', required=True, help='output bag folder: the outputs and a reference to '
                   'the input bag (evaluate and report follow it)')
    p.add_argument('--copy-inputs', action='store_true',
                   help='also copy the input topics into the output bag (self-contained, larger)')
    p.add_argument('--params', default=None,
                   help='ROS 2 parameter file with primary_processing/secondary_processing sections')
    p.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                   help='override one parameter (YAML value), repeatable; primary.NAME or secondary.NAME '
                        'picks the level, a bare name goes to the primary unless only the secondary has it')
    p.add_argument('--sensor-profile', metavar='NAME',
                   help='sensor profile for every node (config/profiles/: navigation_rlg, tactical_fog, '
                        'industrial_mems, consumer_mems, or a profile file); explicit parameters '
                        'override it (both levels; same as --set sensor_profile=NAME)')
    p.add_argument('--calibration-s', type=float, default=600.0,
                   help='free-run evaluation: the invariant is used only during the first S seconds '
                        '(default 600)')
    p.add_argument('--no-variants', action='store_true',
                   help='skip the free-run and open-loop evaluation variants')
    p.add_argument('--no-secondary', action='store_true',
                   help='primary level only (the secondary runs by default when the bag has /gps/fix)')
    p.add_argument('--overwrite', action='store_true', help='replace an existing output folder')
    p.add_argument('--quiet', action='store_true', help='no progress bar')


def parse_sets(items):
    """``NAME=VALUE`` pairs, the value parsed as YAML (so 0.5, true, [1, 2] keep their types)."""
    import yaml
    out = {}
    for item in items:
        name, sep, value = item.partition('=')
        if not sep or not name:
            raise ValueError(f'--set expects NAME=VALUE, got {item!r}')
        out[name.strip()] = yaml.safe_load(value)
    return out


def run(args):
    import sys

    from limu_damping.offline.process import alignment_line, process_bag, summary_line
    overrides = parse_sets(args.set)
    if args.sensor_profile:
        overrides['sensor_profile'] = args.sensor_profile
    summary = process_bag(args.bag, args.out, params_file=args.params, overrides=overrides,
                          calibration_s=args.calibration_s, overwrite=args.overwrite,
                          variants=not args.no_variants, progress=not args.quiet,
                          secondary_enabled=not args.no_secondary, copy_inputs=args.copy_inputs)
    print(summary_line(summary), file=sys.stderr)
    if 'alignment' in summary:
        print(alignment_line(summary['alignment']), file=sys.stderr)
    print(json.dumps(summary))
    if summary['no_output']:
        # the bag is written (inputs and what the levels did produce); the line says what is missing
        from limu_damping.params.exit_codes import NO_OUTPUT
        print('limu-damping process: error: ' + '; '.join(summary['no_output']), file=sys.stderr)
        return NO_OUTPUT
    return 0
