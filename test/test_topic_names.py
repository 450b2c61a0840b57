"""Topic names: relative in the tables (and config/*.yaml), the package's bag layout offline, and
the map between the two that the replayer and the recorder use (limu_damping/params/topics.py)."""
import pytest

from limu_damping.params.topics import (
    bag_name,
    bag_names,
    in_namespace,
    relative_name,
)

#: relative name -> the bag's name (the layout ``simulate`` has always written)
LAYOUT = {'imu/raw': '/limu/imu/raw', 'imu/corrected': '/limu/imu/corrected', 'drift': '/limu/drift',
          'gps/fix': '/gps/fix', 'gps/vel': '/gps/vel', 'truth/odometry': '/limu/truth/odometry',
          'nav/odometry': '/limu/nav/odometry', 'feedback/request': '/limu/feedback/request'}


@pytest.mark.parametrize('relative, recorded', LAYOUT.items())
def test_bag_layout_both_ways(relative, recorded):
    assert bag_name(relative) == recorded
    assert relative_name(recorded) == relative


def test_absolute_and_global_names_stay():
    for name in ('/diagnostics', '/clock', '/tf', '/other/imu'):
        assert bag_name(name) == name
        assert relative_name(name) == name
    # a bag recorded in another namespace: its names under bag_namespace become relative
    assert relative_name('/robot1/imu/raw', '/robot1') == 'imu/raw'
    assert relative_name('/robot1/gps/fix', '/robot1') == 'gps/fix'
    assert relative_name('/limu/imu/raw', '/robot1') == '/limu/imu/raw'
    # '/': every recorded name relative
    assert relative_name('/limu/imu/raw', '/') == 'limu/imu/raw'
    assert relative_name('/clock', '/') == '/clock'


def test_in_namespace():
    assert in_namespace('/robot1/imu/raw', '/robot1') == 'imu/raw'
    assert in_namespace('/robot1/imu/raw', '/robot1/') == 'imu/raw'
    assert in_namespace('/robot10/imu/raw', '/robot1') == '/robot10/imu/raw'
    assert in_namespace('/diagnostics', '/robot1') == '/diagnostics'
    assert in_namespace('/limu/imu/raw', '/') == '/limu/imu/raw'       # root: as it is
    # a recorder's map: live name in its namespace -> the bag's name
    assert bag_name(in_namespace('/robot2/gps/vel', '/robot2')) == '/gps/vel'
    assert bag_name(in_namespace('/robot2/nav/fix', '/robot2')) == '/limu/nav/fix'


def test_only_topic_parameters_are_mapped():
    values = {'imu_topic': 'imu/raw', 'gps_fix_topic': 'gps/fix', 'frame_id': 'limu_link',
              'odometry_topic': '/custom/odom', 'seed': 1}
    assert bag_names(values) == {'imu_topic': '/limu/imu/raw', 'gps_fix_topic': '/gps/fix',
                                 'frame_id': 'limu_link', 'odometry_topic': '/custom/odom',
                                 'seed': 1}


def test_tables_are_relative_and_offline_values_name_the_bag():
    """The node tables hold relative names; the offline tools get the bag's (as they always
    did): every node's topic parameter in both forms."""
    from limu_damping.offline.process import primary_values, secondary_values
    from limu_damping.params.primary import PRIMARY_SPECS
    from limu_damping.params.secondary import SECONDARY_SPECS
    from limu_damping.params.simulator import SIMULATOR_SPECS, simulator_values

    prim, sec = primary_values(), secondary_values()
    for specs, values in ((PRIMARY_SPECS, prim), (SECONDARY_SPECS, sec),
                          (SIMULATOR_SPECS, simulator_values())):
        topics = [s for s in specs if s.name.endswith('_topic')]
        assert topics
        for s in topics:
            assert not s.default.startswith('/'), s.name
            assert values[s.name] == bag_name(s.default), s.name
    assert prim['input_topic'] == '/limu/imu/raw' and sec['gps_fix_topic'] == '/gps/fix'


def test_a_params_file_topic_is_resolved_the_same_way(tmp_path):
    from limu_damping.offline.process import primary_values
    f = tmp_path / 'p.yaml'
    f.write_text("/**/primary_processing:\n  ros__parameters:\n    input_topic: 'imu/other'\n"
                 "    output_topic: '/abs/corrected'\n")
    v = primary_values(f)
    assert v['input_topic'] == '/limu/imu/other' and v['output_topic'] == '/abs/corrected'


def test_nodes_and_launch_name_no_topic_absolute():
    """A node or the launch file that spelled a package topic absolute (``/limu/...``,
    ``/gps/...``) would ignore its namespace: such names come from the (relative) parameter
    tables; docstrings may show the resolved names."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    found = []
    for path in sorted([*(root / 'limu_damping' / 'nodes').rglob('*.py'),
                        *(root / 'launch').glob('*.py')]):
        tree = ast.parse(path.read_text(encoding='utf-8'))
        docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                      if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef,
                                        ast.AsyncFunctionDef))
                      and n.body and isinstance(n.body[0], ast.Expr)
                      and isinstance(n.body[0].value, ast.Constant)}
        found += [f'{path.relative_to(root)}:{n.lineno} {n.value!r}' for n in ast.walk(tree)
                  if isinstance(n, ast.Constant) and isinstance(n.value, str)
                  and id(n) not in docstrings and n.value.startswith(('/limu/', '/gps/'))]
    assert not found, found
