"""The package installs the ROS way: colcon build puts the executables where `ros2 run` looks."""
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXECUTABLES = ['rlg_simulator', 'primary_processing', 'secondary_processing', 'bag_replay', 'limu-damping']


def test_package_xml_is_format_3_ament_python():
    root = ET.parse(REPO / 'package.xml').getroot()
    assert root.tag == 'package' and root.get('format') == '3'
    assert root.findtext('name') == 'limu_damping'
    assert root.find('export').findtext('build_type') == 'ament_python'
    deps = {e.text for e in root.findall('exec_depend')}
    assert {'rclpy', 'sensor_msgs', 'geometry_msgs', 'nav_msgs', 'diagnostic_msgs', 'std_msgs'} <= deps


def test_console_scripts_installed_in_venv():
    bindir = Path(sys.executable).parent
    for name in EXECUTABLES:
        assert (bindir / name).exists(), f'{name} missing from {bindir}'


@pytest.mark.slow
def test_colcon_build_installs_executables_under_lib(tmp_path):
    colcon = Path(sys.executable).parent / 'colcon'
    if not colcon.exists():
        pytest.skip('colcon not installed in this environment')
    src = tmp_path / 'src' / 'limu_damping'
    src.mkdir(parents=True)
    for rel in subprocess.run(['git', 'ls-files'], cwd=REPO, capture_output=True, text=True,
                              check=True).stdout.split():
        if (REPO / rel).is_file():
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / rel, src / rel)
    res = subprocess.run([str(colcon), 'build', '--packages-select', 'limu_damping'], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    lib = tmp_path / 'install' / 'limu_damping' / 'lib' / 'limu_damping'
    for name in EXECUTABLES:
        assert (lib / name).exists(), f'{name} not installed under {lib}'
    share = tmp_path / 'install' / 'limu_damping' / 'share' / 'limu_damping'
    assert (share / 'package.xml').exists()
    assert (tmp_path / 'install' / 'limu_damping' / 'share' / 'ament_index' / 'resource_index'
            / 'packages' / 'limu_damping').exists()
    assert (share / 'launch' / 'pipeline.launch.py').exists()
    for cfg in (REPO / 'config').glob('*.yaml'):
        assert (share / 'config' / cfg.name).exists()
