"""ParamSpec validation, ROS 2 YAML loading, and the ROS side (descriptors, start-up, runtime)."""
import math

import pytest

from limu_damping.params.spec import (
    ParameterError,
    ParamSpec,
    config_dir,
    load_yaml_params,
    resolve,
    spec_table,
)

SPECS = [
    ParamSpec('rate_hz', 1000.0, 'Sample rate, Hz', low=0.0, low_open=True, high=1e5),
    ParamSpec('depth', 100, 'Queue depth', low=1, high=10000),
    ParamSpec('mode', 'a', 'Mode', choices=('a', 'b')),
    ParamSpec('flag', True, 'A switch'),
    ParamSpec('gain', [1.0, 2.0, 3.0], 'Per axis gain', low=0.0),
    ParamSpec('k', 0.5, 'Writable gain', low=0.0, high=1.0, read_only=False),
    ParamSpec('w', 0.5, 'Writable, open bound', low=0.0, low_open=True, read_only=False),
]


def test_defaults_and_coercion():
    v = resolve(SPECS, {'rate_hz': 200, 'depth': 5.0, 'gain': [1, 2, 3]})
    assert v['rate_hz'] == 200.0 and isinstance(v['rate_hz'], float)
    assert v['depth'] == 5 and isinstance(v['depth'], int)
    assert v['gain'] == [1.0, 2.0, 3.0] and v['mode'] == 'a' and v['flag'] is True


@pytest.mark.parametrize('name, value, needle', [
    ('rate_hz', 0.0, '(0.0, 100000.0]'),       # open lower bound excludes 0
    ('rate_hz', -1.0, 'outside'),
    ('rate_hz', math.nan, 'finite'),
    ('rate_hz', 'fast', 'must be a number'),
    ('rate_hz', True, 'must be a number'),      # bool is not a number here
    ('depth', 2.5, 'integer'),
    ('depth', 0, 'outside [1, 10000]'),
    ('mode', 'c', "one of 'a', 'b'"),
    ('mode', 1, 'must be a string'),
    ('flag', 'yes', 'must be a bool'),
    ('gain', [1.0, 2.0], 'must have 3 elements'),
    ('gain', [1.0, -2.0, 3.0], 'outside'),
    ('gain', 1.0, 'must be a list'),
])
def test_bad_values_name_the_parameter_and_range(name, value, needle):
    with pytest.raises(ParameterError) as exc:
        resolve(SPECS, {name: value})
    msg = str(exc.value)
    assert f"'{name}'" in msg and needle in msg and '\n' not in msg


def test_unknown_names():
    with pytest.raises(ParameterError, match="unknown parameter 'rate_hzz'.*known: .*rate_hz"):
        resolve(SPECS, {'rate_hzz': 1.0})
    assert 'rate_hzz' not in resolve(SPECS, {'rate_hzz': 1.0}, strict=False)
    with pytest.raises(ValueError, match='duplicate'):
        spec_table(SPECS + [SPECS[0]])


def test_yaml_loading(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text('/**:\n  ros__parameters:\n    depth: 7\n    mode: b\n'
                 'other_node:\n  ros__parameters:\n    depth: 99\n'
                 'my_node:\n  ros__parameters:\n    rate_hz: 250\n    nested:\n      x: 1\n')
    p = load_yaml_params(f, 'my_node')
    assert p == {'depth': 7, 'mode': 'b', 'rate_hz': 250, 'nested.x': 1}
    # YAML safe_load: no arbitrary objects
    f.write_text('my_node:\n  ros__parameters:\n'
                 '    rate_hz: !!python/object/apply:os.system ["true"]\n')
    with pytest.raises(ParameterError, match=r'p\.yaml: is not valid YAML \(line 3, column 14: '
                                             r'.*constructor'):
        load_yaml_params(f, 'my_node')
    f.write_text('- just\n- a list\n')
    with pytest.raises(ParameterError, match='not a mapping'):
        load_yaml_params(f, 'my_node')
    with pytest.raises(ParameterError, match='missing.yaml: does not exist'):
        load_yaml_params(tmp_path / 'missing.yaml', 'my_node')
    # Wrong types in YAML are caught by resolve with the parameter named.
    f.write_text('my_node:\n  ros__parameters:\n    depth: "ten"\n')
    with pytest.raises(ParameterError, match="'depth' must be a number"):
        resolve(SPECS, load_yaml_params(f, 'my_node'))


CONFIGS = [('rlg_simulator', 'simulator.yaml'), ('primary_processing', 'primary.yaml'),
           ('secondary_processing', 'secondary.yaml')]


@pytest.mark.parametrize('node, name', CONFIGS)
def test_shipped_config_lists_every_parameter_of_its_node(node, name):
    """Both ways: every parameter of the node's table is in config/<file> with its default, and
    the file names nothing else; the file is the rendering of the table (description, allowed
    range, default), so config, ``ros2 param describe`` and the code agree."""
    from limu_damping.cli.config_files import node_specs, render
    specs = node_specs(node)
    values = load_yaml_params(config_dir() / name, node)
    assert set(values) == {s.name for s in specs}
    resolved = resolve(specs, values)                        # strict: no unknown names, all valid
    assert resolved == resolve(specs, {})                    # the defaults are the table's
    assert (config_dir() / name).read_text() == render(node), (
        f'config/{name} is out of date: python -m limu_damping.cli.config_files')


def test_config_numbers_read_alike_in_pyyaml_and_rcl(tmp_path):
    """A float without a dot ('1e-09') is a string to PyYAML's YAML 1.1 and a double to rcl
    (rclpy 7.1.6 reads 1e-09, 1e9 and 1.5e+20 as DOUBLE): the rendering always writes the dot, and
    the parameter-file reader takes the exponent form as rcl does."""
    import yaml

    from limu_damping.cli.config_files import yaml_value
    from limu_damping.params.files import read_params_file
    for v in (1e-09, 1e9, 2.5, 0.0, -3.0e-12, 1.5e+20, math.inf, -math.inf, 7, True, 'x',
              [1e-9, 2.0]):
        text = yaml_value(v)
        assert yaml.safe_load(text) == v and type(yaml.safe_load(text)) is type(v), (v, text)
    f = tmp_path / 'p.yaml'
    f.write_text('n:\n  ros__parameters:\n    a: 1e-09\n    b: 1e9\n    c: [1e-9, 2.0]\n    d: 10\n')
    assert read_params_file(f).sections['n'] == {'a': 1e-09, 'b': 1e9, 'c': [1e-9, 2.0], 'd': 10}


# ------------------------------------------------------------------------------- ROS side

rclpy = pytest.importorskip('rclpy')


@pytest.fixture
def ros_context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.shutdown(context=ctx)


def _node(ctx, overrides=()):
    from rclpy.parameter import Parameter
    return rclpy.create_node('param_probe', context=ctx,
                             parameter_overrides=[Parameter(n, value=v) for n, v in overrides])


def test_descriptors_carry_range_units_and_read_only():
    from rcl_interfaces.msg import ParameterType

    from limu_damping.nodes.common import descriptor
    t = spec_table(SPECS)
    d = descriptor(t['depth'])
    assert d.type == ParameterType.PARAMETER_INTEGER and d.read_only
    assert (d.integer_range[0].from_value, d.integer_range[0].to_value) == (1, 10000)
    d = descriptor(t['k'])
    assert not d.read_only and d.floating_point_range[0].to_value == 1.0
    assert 'Allowed: [0.0, 1.0]' in d.description
    d = descriptor(t['rate_hz'])          # open bound: no ROS range, stated in the constraints
    assert not d.floating_point_range and d.additional_constraints == '(0.0, 100000.0]'
    assert descriptor(t['mode']).additional_constraints == "one of 'a', 'b'"
    # one-sided: no ROS range either (it would show the largest double or int64 as the other end)
    for spec in (ParamSpec('x', 1.0, 'x', low=0.0), ParamSpec('n', 1, 'n', high=5)):
        d = descriptor(spec)
        assert not d.floating_point_range and not d.integer_range
        assert d.additional_constraints == spec.range_text()


def test_no_descriptor_shows_an_infinite_bound():
    """Every parameter of every node: a ROS range has two finite ends of the spec's own."""
    from limu_damping.nodes.common import descriptor
    for node, s in _all_specs():
        d = descriptor(s)
        for r in list(d.floating_point_range) + list(d.integer_range):
            assert (r.from_value, r.to_value) == (s.low, s.high), (node, s.name)
        assert '1.79769' not in d.description + d.additional_constraints, (node, s.name)


@pytest.mark.live
def test_node_params_startup_validation(ros_context):
    from limu_damping.nodes.common import NodeParams
    node = _node(ros_context, [('rate_hz', 500), ('mode', 'b')])   # int for a double is fine
    try:
        p = NodeParams(node, SPECS)
        assert p['rate_hz'] == 500.0 and p['mode'] == 'b' and p['depth'] == 100
    finally:
        node.destroy_node()
    for bad, needle in ((('rate_hz', -1.0), "'rate_hz'"), (('mode', 'z'), "'mode'"),
                        (('typo', 1), "unknown parameter 'typo'")):
        node = _node(ros_context, [bad])
        try:
            with pytest.raises(ParameterError, match=needle):
                NodeParams(node, SPECS)
        finally:
            node.destroy_node()


@pytest.mark.live
def test_node_params_runtime_changes(ros_context):
    from rclpy.parameter import Parameter

    from limu_damping.nodes.common import NodeParams
    node = _node(ros_context)
    seen = []
    try:
        p = NodeParams(node, SPECS, on_change=lambda n, v: seen.append((n, v)))
        ok, = node.set_parameters([Parameter('k', value=0.25)])
        assert ok.successful and p['k'] == 0.25 and seen == [('k', 0.25)]
        bad, = node.set_parameters([Parameter('k', value=2.0)])
        assert not bad.successful and 'k' in bad.reason and p['k'] == 0.25   # ROS range
        bad, = node.set_parameters([Parameter('w', value=0.0)])            # open bound: ours
        assert not bad.successful and "'w'" in bad.reason and p['w'] == 0.5
        ro, = node.set_parameters([Parameter('depth', value=5)])
        assert not ro.successful and p['depth'] == 100
        assert seen == [('k', 0.25)]
        # an integer for a double stays a double (ros2 param set /node k 1)
        ok, = node.set_parameters([Parameter('k', value=1)])
        assert ok.successful and p['k'] == 1.0 and seen[-1] == ('k', 1.0)
        assert node.get_parameter('k').type_ == Parameter.Type.DOUBLE
        assert isinstance(node.get_parameter('k').value, float)
        bad, = node.set_parameters([Parameter('k', value='high')])          # our check names it
        assert not bad.successful and "'k' must be a number" in bad.reason
    finally:
        node.destroy_node()


@pytest.mark.live
def test_an_integer_given_for_a_double_is_declared_a_double(ros_context):
    """``-p rate_hz:=500`` or ``rate_hz: 500`` in YAML: the parameter is a double (describe and
    get agree; ``dynamic_typing`` alone would make it an integer parameter)."""
    from rcl_interfaces.msg import ParameterType
    from rclpy.parameter import Parameter

    from limu_damping.nodes.common import NodeParams
    node = _node(ros_context, [('rate_hz', 500), ('gain', [1, 2, 3])])
    try:
        p = NodeParams(node, SPECS)
        assert p['rate_hz'] == 500.0 and p['gain'] == [1.0, 2.0, 3.0]
        assert node.get_parameter('rate_hz').type_ == Parameter.Type.DOUBLE
        assert node.get_parameter('gain').type_ == Parameter.Type.DOUBLE_ARRAY
        assert node.describe_parameter('rate_hz').type == ParameterType.PARAMETER_DOUBLE
        assert node.get_parameter('depth').type_ == Parameter.Type.INTEGER
    finally:
        node.destroy_node()


# --------------------------------------------------------- every spec of every node, rejected

def _node_tables():
    """``{node: specs}`` for every node (limu_damping/params/* and the node-only tables)."""
    from limu_damping.cli.config_files import node_specs
    from limu_damping.nodes.bag_replay import REPLAY_SPECS
    from limu_damping.nodes.recorder import RECORDER_SPECS
    tables = {node: list(node_specs(node))
              for node in ('primary_processing', 'secondary_processing', 'rlg_simulator')}
    tables['bag_replay'] = list(REPLAY_SPECS)
    tables['recorder'] = list(RECORDER_SPECS)
    return tables


def _out_of_range(spec):
    """Values just outside each bound of ``spec`` (an open bound itself; none if unbounded)."""
    if spec.choices is not None:
        return [spec.choices[0] + '_not_a_choice', '']
    bad = []
    if spec.low is not None:
        bad.append(spec.low - (1 if spec.kind is int else max(1e-6 * abs(spec.low), 1e-9)))
        if spec.low_open:
            bad.append(spec.low)
    if spec.high is not None:
        bad.append(spec.high + (1 if spec.kind is int else max(1e-6 * abs(spec.high), 1e-9)))
        if spec.high_open:
            bad.append(spec.high)
    if spec.kind is int:
        bad = [int(b) if float(b).is_integer() else b for b in bad]
    elif spec.kind is list:            # one element out of range
        bad = [[b] + list(spec.default[1:]) if spec.default else [b] for b in bad]
    return bad


def _wrong_type(spec):
    kind = spec.kind
    if kind is bool:
        return ['yes', 1, None]
    if kind is str:
        return [3, 1.5, True, ['a']]
    if kind is list:
        return ['1.0, 2.0', 1.0, ['x'] * max(len(spec.default), 1), [True] * max(len(spec.default), 1)]
    out = ['1.0', True, None, [spec.default], math.inf, math.nan]
    if kind is int:
        out.append(spec.default + 0.5)
    return out


def _all_specs():
    return [(node, s) for node, specs in _node_tables().items() for s in specs]


def test_every_spec_default_is_valid_and_its_range_is_stated():
    n = 0
    for node, s in _all_specs():
        assert s.validate(s.default) == (list(s.default) if s.kind is list else s.default), (node, s)
        assert s.description.strip(), (node, s.name)
        if s.low is not None or s.high is not None or s.choices is not None:
            assert s.range_text() not in ('', 'any ' + s.kind.__name__)
        n += 1
    assert n > 200                        # every table was walked (the count grows, never shrinks)


def test_every_spec_rejects_out_of_range_and_wrong_type_naming_it():
    """Resolve (what the nodes' start-up and load_params use) refuses, for every parameter of every
    node, each value just outside each bound (and an open bound itself) and each value of a wrong
    type; the one-line message names the parameter."""
    from limu_damping.params.lifetime import LIFETIME_SPECS
    from limu_damping.params.simulator import NODE_ONLY, SIMULATOR_SPECS
    from limu_damping.params.spec import load_params
    lifetime = {s.name for s in LIFETIME_SPECS}
    n_range = n_type = 0
    for node, s in _all_specs():
        for kind, values in (('range', _out_of_range(s)), ('type', _wrong_type(s))):
            for bad in values:
                with pytest.raises(ParameterError) as exc:
                    resolve([s], {s.name: bad})
                msg = str(exc.value)
                assert f"'{s.name}'" in msg and '\n' not in msg, (node, s.name, bad, msg)
                if kind == 'range':
                    n_range += 1
                else:
                    n_type += 1
    assert n_range > 150 and n_type > 600, (n_range, n_type)
    # the same through load_params with the node's whole table and its shipped YAML defaults
    for node, cfg in (('primary_processing', 'primary.yaml'), ('secondary_processing', 'secondary.yaml'),
                      ('rlg_simulator', 'simulator.yaml')):
        core = SIMULATOR_SPECS if node == 'rlg_simulator' else _node_tables()[node]
        ignore = NODE_ONLY if node == 'rlg_simulator' else ()
        load_params(core, node, cfg, ignore=ignore)             # the shipped file is valid
        shipped = {k: v for k, v in load_yaml_params(config_dir() / cfg, node).items()
                   if k not in ignore}
        for i, s in enumerate(core):
            for bad in _out_of_range(s)[:1] + _wrong_type(s)[:1]:
                with pytest.raises(ParameterError, match=f"'{s.name}'"):
                    resolve(core, {**shipped, s.name: bad})     # what load_params resolves
                # (it re-reads the YAML: ~10 ms); the offline tools drop the lifetime parameters
                if i % 10 == 0 and s.name not in lifetime:
                    with pytest.raises(ParameterError, match=f"'{s.name}'"):
                        load_params(core, node, cfg, overrides={s.name: bad}, ignore=ignore)


@pytest.mark.parametrize('node', ['primary_processing', 'secondary_processing', 'rlg_simulator'])
@pytest.mark.live
def test_real_node_startup_refuses_bad_values(node, ros_env, tmp_path):
    """Each node as an OS process: an out-of-range value, a wrong type (command line and parameter
    file) and an unknown name each end the start-up with exit 2 and one line naming the parameter
    (no traceback). The processes of one node run in parallel; a refused start exits before the
    node's processor (numba, scipy) is imported: 4.5-8 s wall per node at load 14-18."""
    import subprocess
    import sys
    # the last of each: a string that is no topic name
    bad = {'primary_processing': [('K_omega', '1.5'), ('window_length', '2.5'),
                                  ('nav_fix_topic', 'nav fix')],
           'secondary_processing': [('damping_mode', 'fast'), ('minor_per_major', '0'),
                                    ('filter_period_s', 'true'), ('hampel_abc', '[1.0, 2.0]'),
                                    ('odometry_topic', 'nav//odometry')],
           'rlg_simulator': [('seed', '-1'), ('scenario', '3'), ('imu_rate_hz', '0'),
                             ('gps_outage_windows_s', '[1.0, 2.0, 3.0]'), ('imu_topic', '1imu')]}[node]
    # the parameter file sets the first one to "text" (a wrong type, or not one of the choices)
    pfile = tmp_path / 'bad.yaml'
    pfile.write_text(f'/**/{node}:\n  ros__parameters:\n    {bad[0][0]}: "text"\n')
    cmd = [sys.executable, '-m', f'limu_damping.nodes.{node}', '--ros-args']
    runs = [(name, cmd + ['-p', f'{name}:={value}']) for name, value in bad]
    runs += [(bad[0][0], cmd + ['--params-file', str(pfile)]),
             ('typo_parameter', cmd + ['-p', 'typo_parameter:=1'])]
    procs = [(name, subprocess.Popen(c, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)) for name, c in runs]
    for name, p in procs:
        try:
            out, err = p.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            p.kill()
            raise AssertionError(f'{node} with a bad {name} did not exit') from None
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert p.returncode == 2, (name, p.returncode, err)
        assert 'Traceback' not in err and len(lines) == 1, (name, err)
        assert lines[0].startswith(f'{node}: error:') and f"'{name}'" in lines[0], (name, err)
