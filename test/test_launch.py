"""launch/pipeline.launch.py parses, and everything it names exists in the package."""
import ast
import importlib.util
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LAUNCH = REPO / 'launch' / 'pipeline.launch.py'


def _named(kind):
    tree = ast.parse(LAUNCH.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == kind and isinstance(node.value, ast.Constant):
            found.add(node.value.value)
    return found


def test_launch_file_parses_and_names_existing_executables():
    executables = _named('executable')
    assert executables == {'rlg_simulator', 'bag_replay', 'primary_processing', 'secondary_processing'}
    setup = (REPO / 'setup.py').read_text()
    scripts = set(re.findall(r"'([\w-]+) = limu_damping", setup))
    assert executables <= scripts


def test_launch_file_config_files_exist():
    configs = set(re.findall(r"'(\w+\.yaml)'", LAUNCH.read_text()))
    assert configs == {'simulator.yaml', 'primary.yaml', 'secondary.yaml'}
    for name in configs:
        assert (REPO / 'config' / name).is_file(), name


def test_launch_description_loads_where_launch_exists():
    if importlib.util.find_spec('launch') is None or importlib.util.find_spec('launch_ros') is None:
        pytest.skip('ROS 2 launch/launch_ros are not installable from PyPI here; run on a Jazzy machine')
    spec = importlib.util.spec_from_file_location('pipeline_launch', LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.generate_launch_description().entities
