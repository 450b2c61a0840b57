"""launch/pipeline.launch.py: it parses and names what exists; where ROS 2 launch is installed (a Jazzy
machine) it loads without deprecation warnings, refuses bad arguments in one line, and runs the
pipeline to the end of the input with every raw sample corrected."""
import ast
import importlib.util
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LAUNCH = REPO / 'launch' / 'pipeline.launch.py'
ARGUMENTS = {'source', 'namespace', 'scenario', 'duration_s', 'seed', 'bag', 'rate', 'use_sim_time',
             'end_with_input', 'sensor_profile'}


def _keywords(kind):
    tree = ast.parse(LAUNCH.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == kind and isinstance(node.value, ast.Constant):
            found.add(node.value.value)
    return found


def _declared():
    tree = ast.parse(LAUNCH.read_text())
    return {n.args[0].value for n in ast.walk(tree) if isinstance(n, ast.Call)
            and getattr(n.func, 'id', '') == 'DeclareLaunchArgument'}


def test_launch_file_parses_and_names_existing_executables():
    executables = _keywords('executable')
    assert executables == {'rlg_simulator', 'bag_replay', 'primary_processing', 'secondary_processing'}
    setup = (REPO / 'setup.py').read_text()
    scripts = set(re.findall(r"'([\w-]+) = limu_damping", setup))
    assert executables <= scripts


def test_launch_file_passes_the_profile_not_the_shipped_config_files():
    """The nodes read config/<node>.yaml themselves as their defaults; given as a parameter file it
    would make every value explicit and hide the sensor profile."""
    text = LAUNCH.read_text()
    assert not re.findall(r"'(\w+\.yaml)'", text)
    assert text.count("'sensor_profile': LaunchConfiguration('sensor_profile')") == 3


def test_launch_file_declares_its_arguments_and_no_deprecated_api():
    assert _declared() == ARGUMENTS
    text = LAUNCH.read_text()
    # deprecated since Humble (a 6-line warning on every launch, --show-args included)
    assert 'LaunchConfigurationEquals' not in text and 'LaunchConfigurationNotEquals' not in text


def _launch_available() -> bool:
    return all(importlib.util.find_spec(m) is not None for m in ('launch', 'launch_ros'))


def _installed_prefix():
    """The ament prefix this package is installed in (colcon), or None (pip path)."""
    try:
        from ament_index_python.packages import get_package_prefix
        prefix = Path(get_package_prefix('limu_damping'))
    except Exception:  # noqa: BLE001 - not installed through ament
        return None
    return prefix if (prefix / 'lib' / 'limu_damping' / 'rlg_simulator').exists() else None


needs_launch = pytest.mark.skipif(not _launch_available(), reason=(
    'ROS 2 launch/launch_ros are not on PyPI: these run on a Jazzy machine (colcon test)'))


@needs_launch
def test_launch_description_loads_without_deprecation_warnings():
    spec = importlib.util.spec_from_file_location('pipeline_launch', LAUNCH)
    module = importlib.util.module_from_spec(spec)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        spec.loader.exec_module(module)
        description = module.generate_launch_description()
    # launch's own deprecations (LaunchConfigurationEquals and the like) are attributed to the
    # caller; lark, which launch imports, warns about Python 3.12's sre_parse on its own account
    ours = [f'{w.filename}: {w.message}' for w in caught
            if issubclass(w.category, DeprecationWarning) and '/lark/' not in w.filename]
    assert not ours, ours
    from launch.actions import DeclareLaunchArgument
    names = {e.name for e in description.entities if isinstance(e, DeclareLaunchArgument)}
    assert names == ARGUMENTS


#: ``ros2 launch`` without ros2cli: the same LaunchService run on the file with ``name:=value``
RUNNER = """
import sys
from launch import LaunchService
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
args = [a.split(':=', 1) for a in sys.argv[2:]]
ls = LaunchService(argv=sys.argv[2:])
ls.include_launch_description(IncludeLaunchDescription(
    PythonLaunchDescriptionSource(sys.argv[1]), launch_arguments=args))
sys.exit(ls.run())
"""


def _launch(args, ros_env, timeout):
    return subprocess.run([sys.executable, '-c', RUNNER, str(LAUNCH), *args], env=ros_env,
                          capture_output=True, text=True, timeout=timeout)


@needs_launch
@pytest.mark.parametrize('args, needle', [
    (['source:=boat'], "source:='boat' is not one of simulator, bag"),
    (['source:=bag'], 'source:=bag needs bag:=/path/to/bag'),
    (['source:=bag', 'bag:=/no/such/bag'], 'bag:=/no/such/bag is not a rosbag2 folder'),
    (['end_with_input:=maybe'], "end_with_input:='maybe' is not 'true' or 'false'"),
])
def test_bad_launch_arguments_end_the_launch_with_one_line(args, needle, ros_env):
    if _installed_prefix() is None:
        pytest.skip('the package is not installed through ament (colcon build) here')
    r = _launch(args, ros_env, timeout=60)
    assert r.returncode != 0, r.stdout + r.stderr
    errors = [ln for ln in (r.stdout + r.stderr).splitlines() if 'ERROR' in ln]
    assert len(errors) == 1 and needle in errors[0], r.stdout + r.stderr
    assert 'Traceback' not in r.stdout + r.stderr


@needs_launch
@pytest.mark.live
@pytest.mark.slow
def test_launch_runs_the_pipeline_to_the_end_of_the_input(ros_env):
    """Simulator -> primary -> secondary in a namespace, 20 s at real time: the primary corrects
    every raw sample from the first (the simulator waited for it), the secondary runs, and the
    launch ends by itself when the simulator has finished (end_with_input)."""
    if _installed_prefix() is None:
        pytest.skip('the package is not installed through ament (colcon build) here')
    duration = 20
    r = _launch([f'duration_s:={duration}', 'scenario:=static', 'namespace:=launch_test'], ros_env,
                timeout=600)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert f'finished: {duration * 1000} IMU samples published' in out, out
    assert 'rlg_simulator ended: the processing nodes finish its data' in out, out
    assert out.count('ended (') == 2, out           # primary, then secondary: input ended, exiting
    m = re.search(r'primary processing: samples in (\d+), out (\d+)', out)
    assert m and int(m.group(1)) == int(m.group(2)) == duration * 1000, out
    assert 'secondary processing' in out, out
    # the start-up lines name the topics resolved in the namespace
    assert 'primary processing /launch_test/imu/raw -> /launch_test/imu/corrected' in out, out
    assert '/launch_test/gps/fix' in out, out
    assert not re.search(r'process has died.*(primary|secondary)_processing', out), out
    assert os.environ.get('ROS_DOMAIN_ID') == ros_env.get('ROS_DOMAIN_ID')
