"""Parameter files: rcl's section matching, one-line errors for missing or malformed files and for
sections that apply to no node, from the library, every node process and ``limu-damping``."""
import subprocess
import sys

import pytest

from limu_damping.params.files import (
    check_sections_for_node,
    check_sections_known,
    params_files_in_args,
    pattern_matches,
    read_params_file,
)
from limu_damping.params.spec import ParameterError

#: (section pattern, node fqn, applies) -- what rclpy 7.1.6 does (checked live below)
PATTERNS = [
    ('primary_processing', '/primary_processing', True),
    ('primary_processing', '/limu/primary_processing', False),
    ('/primary_processing', '/limu/primary_processing', False),
    ('/**/primary_processing', '/limu/primary_processing', True),
    ('/**/primary_processing', '/primary_processing', True),
    ('/**/primary_processing', '/a/b/primary_processing', True),
    ('/limu/primary_processing', '/limu/primary_processing', True),
    ('limu/primary_processing', '/limu/primary_processing', True),
    ('/*/primary_processing', '/limu/primary_processing', True),
    ('/*/primary_processing', '/a/b/primary_processing', False),
    ('/**', '/limu/primary_processing', True),
    ('/limu/*', '/limu/primary_processing', True),
    ('primary_procesing', '/primary_processing', False),
    ('/robot1/primary_processing', '/robot2/primary_processing', False),
]


@pytest.mark.parametrize('pattern, fqn, applies', PATTERNS)
def test_section_patterns_match_as_rcl_does(pattern, fqn, applies):
    assert pattern_matches(pattern, fqn) is applies


@pytest.mark.live
def test_section_patterns_agree_with_rclpy(tmp_path):
    """The table above against rclpy itself: the overrides a node of that name and namespace gets."""
    import rclpy
    from rclpy.node import Node
    for i, (pattern, fqn, applies) in enumerate(PATTERNS):
        path = tmp_path / f'p{i}.yaml'
        path.write_text(f"'{pattern}':\n  ros__parameters:\n    x: 1\n")
        ns, name = fqn.rsplit('/', 1)
        ctx = rclpy.Context()
        rclpy.init(args=['probe', '--ros-args', '--params-file', str(path)], context=ctx)
        try:
            node = Node(name, namespace=ns or '/', context=ctx)
            got = 'x' in node._parameter_overrides
            node.destroy_node()
        finally:
            rclpy.shutdown(context=ctx)
        assert got is applies, (pattern, fqn)


def _write(tmp_path, text, name='p.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize('text, needle', [
    (None, 'does not exist'),
    ('a: [1, 2\n', 'is not valid YAML (line 1, column 4: while parsing a flow sequence'),
    ('x:\n  ros__parameters:\n    y: !!python/object/apply:os.system ["true"]\n',
     'is not valid YAML (line 3, column 8:'),
    ('- a\n- b\n', 'is not a mapping of node names to ros__parameters (found a list)'),
    ('node:\n  a: 1\n', "section 'node' has no ros__parameters mapping"),
    ('node:\n  ros__parameters: 5\n', "section 'node' has no ros__parameters mapping"),
    ('node:\n  ros__parameters:\n    w: [1, 2.0]\n', "parameter 'w' of section 'node' mixes types"),
    ('node:\n  ros__parameters:\n    w: [[1], [2]]\n', "parameter 'w' of section 'node' is a list of"),
    ('/limu/primary_*:\n  ros__parameters:\n    w: 1\n',
     "section '/limu/primary_*' is not a node name pattern"),
])
def test_malformed_files_one_line_naming_the_file(tmp_path, text, needle):
    path = tmp_path / 'p.yaml' if text is None else _write(tmp_path, text)
    with pytest.raises(ParameterError) as exc:
        read_params_file(path)
    msg = str(exc.value)
    assert msg.startswith(f'params file {path}: ') and needle in msg and '\n' not in msg, msg


def test_sections_for_a_node_and_for_the_package(tmp_path):
    shared = read_params_file(_write(tmp_path, (
        '/**:\n  ros__parameters:\n    use_sim_time: true\n'
        '/**/primary_processing:\n  ros__parameters:\n    K_omega: 0.5\n    nested:\n      x: 1\n'
        'robot_state_publisher:\n  ros__parameters:\n    publish_frequency: 10.0\n')))
    check_sections_for_node([shared], '/limu/primary_processing')     # other packages' nodes: fine
    assert shared.parameters_for('/limu/primary_processing') == {'use_sim_time': True,
                                                                  'K_omega': 0.5, 'nested.x': 1}
    assert shared.parameters_for_name('secondary_processing') == {'use_sim_time': True}
    typo = read_params_file(_write(tmp_path, '/**/primary_procesing:\n  ros__parameters:\n'
                                             '    K_omega: 0.5\n', 'typo.yaml'))
    with pytest.raises(ParameterError, match=r"typo\.yaml: section '/\*\*/primary_procesing' applies "
                                             r"to no node \(did you mean 'primary_processing'\?\)"):
        check_sections_for_node([shared, typo], '/limu/primary_processing')
    other = read_params_file(_write(tmp_path, 'secondary_processing:\n  ros__parameters:\n'
                                              '    imu_lag_s: 0.5\n', 'other.yaml'))
    with pytest.raises(ParameterError, match=r"other\.yaml: no section applies to node "
                                             r"/limu/primary_processing \(sections: "
                                             r"'secondary_processing'; e\.g\. /\*\*/primary_processing:\)"):
        check_sections_for_node([other], '/limu/primary_processing')
    empty = read_params_file(_write(tmp_path, '', 'empty.yaml'))
    with pytest.raises(ParameterError, match='empty.yaml: is empty'):
        check_sections_for_node([empty], '/primary_processing')
    # the package's own tools: every section must be for one of its nodes
    check_sections_known(other)
    with pytest.raises(ParameterError, match="'robot_state_publisher' applies to no node of "
                                             'limu_damping; nodes: rlg_simulator'):
        check_sections_known(shared)


def test_params_files_in_args():
    args = ['node', '--params-file', 'not_ros.yaml', '--ros-args', '-p', 'a:=1', '--params-file',
            'a.yaml', '--', 'x', '--ros-args', '--params-file', 'b.yaml']
    assert params_files_in_args(args) == ['a.yaml', 'b.yaml']


NODES = ['rlg_simulator', 'primary_processing', 'secondary_processing', 'bag_replay']


@pytest.mark.live
@pytest.mark.slow
def test_every_node_and_the_cli_refuse_a_bad_params_file_in_one_line(tmp_path, ros_env):
    """Missing, malformed, a misspelled section and a file with no section for the node: exit 2 and
    one line naming the file and the problem (rclpy.init alone prints a 15-line traceback and exits
    1), from each node process and from ``limu-damping run`` / ``process`` / ``simulate``."""
    files = {
        'missing': (tmp_path / 'missing.yaml', 'missing.yaml: does not exist'),
        'malformed': (_write(tmp_path, '/**:\n  ros__parameters:\n    a: [1, 2\n', 'bad.yaml'),
                      'bad.yaml: is not valid YAML (line 3'),
        'typo': (_write(tmp_path, '/**:\n  ros__parameters:\n    use_sim_time: false\n'
                        'primary_procesing:\n  ros__parameters:\n    K_omega: 0.5\n', 'typo.yaml'),
                 "typo.yaml: section 'primary_procesing' applies to no node"),
    }
    runs = []
    for node in NODES:
        cmd = [sys.executable, '-m', f'limu_damping.nodes.{node}', '--ros-args']
        for kind, (path, needle) in files.items():
            runs.append((node, kind, needle, cmd + ['--params-file', str(path)]))
        other = 'secondary_processing' if node != 'secondary_processing' else 'primary_processing'
        path = _write(tmp_path, f'{other}:\n  ros__parameters:\n    use_sim_time: false\n',
                      f'for_{other}_{node}.yaml')
        runs.append((node, 'no_section', f'no section applies to node /limu/{node}',
                     cmd + ['--params-file', str(path)]))
    # what rcl itself refuses: its log line and traceback become one line
    runs.append(('primary_processing', 'bad_remap', "invalid ROS arguments: failed to initialize "
                 "rcl: Couldn't parse remap rule: '-r foo'",
                 [sys.executable, '-m', 'limu_damping.nodes.primary_processing', '--ros-args', '-r',
                  'foo']))
    cli = [sys.executable, '-m', 'limu_damping.cli.main']
    for who, kind, args in (
            ('run', 'missing', ['--duration', '1']),
            ('process', 'malformed', [str(tmp_path / 'no_bag'), '--out', str(tmp_path / 'o')]),
            ('simulate', 'typo', ['--duration', '1', '--out', str(tmp_path / 's')])):
        path, needle = files[kind]
        runs.append((f'limu-damping {who}', kind, needle, cli + [who] + args + ['--params', str(path)]))
    procs = [(who, kind, needle, subprocess.Popen(cmd, env=ros_env, stdout=subprocess.PIPE,
                                                  stderr=subprocess.PIPE, text=True))
             for who, kind, needle, cmd in runs]
    for who, kind, needle, p in procs:
        try:
            _, err = p.communicate(timeout=180)
        except subprocess.TimeoutExpired:
            p.kill()
            raise AssertionError(f'{who} with a {kind} params file did not exit') from None
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert p.returncode == 2 and len(lines) == 1, (who, kind, p.returncode, err)
        assert lines[0].startswith(f'{who}: error: ') and needle in lines[0], (who, kind, err)
