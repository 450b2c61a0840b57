"""ParamSpec validation, ROS 2 YAML loading, and the ROS side (descriptors, start-up, runtime)."""
import math

import pytest

from limu_damping.params.spec import (ParameterError, ParamSpec, config_dir, load_yaml_params,
                                      resolve, spec_table)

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
    with pytest.raises(ParameterError, match='cannot read parameter file'):
        load_yaml_params(f, 'my_node')
    f.write_text('- just\n- a list\n')
    with pytest.raises(ParameterError, match='not a mapping'):
        load_yaml_params(f, 'my_node')
    with pytest.raises(ParameterError, match='cannot read'):
        load_yaml_params(tmp_path / 'missing.yaml', 'my_node')
    # Wrong types in YAML are caught by resolve with the parameter named.
    f.write_text('my_node:\n  ros__parameters:\n    depth: "ten"\n')
    with pytest.raises(ParameterError, match="'depth' must be a number"):
        resolve(SPECS, load_yaml_params(f, 'my_node'))


def test_shipped_simulator_yaml_is_complete_and_valid():
    from limu_damping.params.simulator import SIMULATOR_SPECS
    values = load_yaml_params(config_dir() / 'simulator.yaml', 'rlg_simulator')
    resolved = resolve(SIMULATOR_SPECS, values)             # strict: no unknown names
    assert set(values) == {s.name for s in SIMULATOR_SPECS}
    assert resolved['scenario'] in ('static', 'turntable', 'vehicle')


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
    finally:
        node.destroy_node()
