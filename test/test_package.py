"""The package installs the ROS way: package.xml names what the code imports, the version minimums
agree, the executables are where this install's layout puts them, and colcon build + colcon test pass
in a fresh workspace."""
import ast
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import xml.etree.ElementTree as ET
from importlib.metadata import distribution
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXECUTABLES = ['rlg_simulator', 'primary_processing', 'secondary_processing', 'bag_replay',
               'limu-damping', 'precompile']

#: top-level Python module -> its rosdep key (ROS packages: the module is the package name)
ROSDEP_KEY = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
              'matplotlib': 'python3-matplotlib', 'tqdm': 'python3-tqdm'}
#: imported, without a rosdep key: pip (named in package.xml's comments and docs/jazzy.md)
PIP_ONLY = {'rosbags', 'pymap3d', 'allantools', 'numba', 'dask', 'distributed', 'pyarrow'}
#: rosdep key -> PyPI distribution (setup.py install_requires)
PYPI_NAME = {'python3-numpy': 'numpy', 'python3-scipy': 'scipy', 'python3-yaml': 'PyYAML',
             'python3-matplotlib': 'matplotlib', 'python3-tqdm': 'tqdm'}


def _package_xml():
    return ET.parse(REPO / 'package.xml').getroot()


def _third_party_imports() -> set[str]:
    files = list((REPO / 'limu_damping').rglob('*.py')) + list((REPO / 'launch').glob('*.py'))
    found = set()
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found.update(a.name.split('.')[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                found.add(node.module.split('.')[0])
    return {m for m in found if m not in sys.stdlib_module_names and m != 'limu_damping'}


def test_package_xml_is_format_3_ament_python():
    root = _package_xml()
    assert root.tag == 'package' and root.get('format') == '3'
    assert root.findtext('name') == 'limu_damping'
    assert root.find('export').findtext('build_type') == 'ament_python'


def test_package_xml_exec_depends_are_the_imports():
    """Both ways: every import has an exec_depend (or is a named pip-only library), and every
    exec_depend is imported (`ros2 pkg xml` / rosdep install what the code needs, nothing else)."""
    deps = {e.text for e in _package_xml().findall('exec_depend')}
    imports = _third_party_imports()
    needed = {ROSDEP_KEY.get(m, m) for m in imports - PIP_ONLY}
    assert needed - deps == set(), 'imported but not in package.xml'
    assert deps - needed == set(), 'in package.xml but not imported'
    comments = (REPO / 'package.xml').read_text()
    for name in PIP_ONLY:
        assert imports >= {name} and re.search(rf'pip-only.*\b{name}>=', comments, re.I), name


def _minimums_from_setup() -> dict[str, str]:
    text = (REPO / 'setup.py').read_text()
    return dict(re.findall(r"'([A-Za-z][\w-]*)>=([\w.]+)'", text))


def test_version_minimums_agree():
    """package.xml (version_gte), setup.py (install_requires, extras) and the comments name the same
    minimums, and the Ubuntu 24.04 test environment pins exactly them where PyPI has them."""
    root = _package_xml()
    xml_min = {e.text: e.get('version_gte') for e in root.findall('exec_depend')
               if e.get('version_gte')}
    setup_min = _minimums_from_setup()
    assert set(xml_min) == set(PYPI_NAME)
    for key, version in xml_min.items():
        assert setup_min[PYPI_NAME[key]] == version, key
    comments = (REPO / 'package.xml').read_text()
    for name in PIP_ONLY:
        dist = {'allantools': 'AllanTools'}.get(name, name)
        assert re.search(rf'\b{name}>={re.escape(setup_min[dist])}\b', comments), name
    pins = dict(re.findall(r'^([A-Za-z][\w-]*)==([\w.]+)', (REPO / 'requirements-ubuntu2404.txt')
                           .read_text(), re.M))
    for dist, version in setup_min.items():
        if dist == 'matplotlib':      # Ubuntu's 3.6.3 has no cp312 wheel: the oldest that has
            assert pins[dist] >= version
        else:
            assert pins[dist] == version, dist
    assert re.search(r"python_requires='>=3\.11'", (REPO / 'setup.py').read_text())


def _script_dirs() -> list[Path]:
    """Where an install puts console scripts: next to the interpreter (pip into a venv), or
    ``<prefix>/lib/limu_damping`` (setup.cfg; colcon, where ``ros2 run`` looks; also a legacy
    editable install)."""
    dirs = [Path(sysconfig.get_path('scripts')), Path(sys.executable).parent,
            Path(sys.prefix) / 'lib' / 'limu_damping']
    # <prefix>/lib/pythonX.Y/site-packages for an installed copy; the source tree (its egg-info)
    # when the distribution found is the editable one in the working directory
    site = Path(distribution('limu_damping').locate_file('')).resolve()
    if len(site.parents) > 2:
        dirs.append(site.parents[2] / 'lib' / 'limu_damping')
    try:
        from ament_index_python.packages import get_package_prefix
        dirs.append(Path(get_package_prefix('limu_damping')) / 'lib' / 'limu_damping')
    except Exception:  # noqa: BLE001 - not installed through ament (pip path)
        pass
    return dirs


def test_console_scripts_declared_and_installed():
    eps = {ep.name: ep for ep in distribution('limu_damping').entry_points
           if ep.group == 'console_scripts'}
    assert set(eps) == set(EXECUTABLES)
    for name in EXECUTABLES:
        assert callable(eps[name].load()), name
    dirs = _script_dirs()
    for name in EXECUTABLES:
        assert any((d / name).is_file() for d in dirs), f'{name} in none of {dirs}'


def _copy_sources(dest: Path) -> None:
    for rel in subprocess.run(['git', 'ls-files'], cwd=REPO, capture_output=True, text=True,
                              check=True).stdout.split():
        if (REPO / rel).is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / rel, dest / rel)


#: what the nested ``colcon test`` runs: the package's own checks, the parameter and launch-file tests
#: (the whole suite under colcon test is the same suite as here, minutes longer)
COLCON_TEST_SELECTION = ['-m', 'not live and not slow', 'test/test_package.py', 'test/test_params.py',
                         'test/test_params_files.py', 'test/test_launch.py']


@pytest.mark.slow
def test_colcon_build_and_test_in_a_fresh_workspace(tmp_path):
    """colcon-common-extensions from PyPI, as on a Jazzy machine: ``colcon build`` installs the
    executables under lib/limu_damping and the data under share/, then ``colcon test
    --return-code-on-test-failure`` runs the package's tests against that install and passes."""
    if os.environ.get('LIMU_IN_COLCON_TEST'):
        pytest.skip('already inside colcon test')
    colcon = shutil.which('colcon', path=str(Path(sys.executable).parent)) or shutil.which('colcon')
    if colcon is None:
        pytest.skip('colcon not installed in this environment (requirements.txt pins it)')
    _copy_sources(tmp_path / 'src' / 'limu_damping')
    env = {**os.environ, 'LIMU_IN_COLCON_TEST': '1'}
    res = subprocess.run([colcon, 'build', '--packages-select', 'limu_damping'], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, res.stdout + res.stderr
    prefix = tmp_path / 'install' / 'limu_damping'
    for name in EXECUTABLES:
        assert (prefix / 'lib' / 'limu_damping' / name).exists(), f'{name} not under lib/'
    share = prefix / 'share' / 'limu_damping'
    assert (share / 'package.xml').exists() and (share / 'launch' / 'pipeline.launch.py').exists()
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'limu_damping').exists()
    for cfg in [*(REPO / 'config').glob('*.yaml'), *(REPO / 'config').glob('*.xml')]:
        assert (share / 'config' / cfg.name).exists()
    res = subprocess.run([colcon, 'test', '--packages-select', 'limu_damping',
                          '--return-code-on-test-failure', '--pytest-args', *COLCON_TEST_SELECTION],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    log = (tmp_path / 'log' / 'latest_test' / 'limu_damping' / 'stdout_stderr.log')
    out = log.read_text() if log.exists() else res.stdout + res.stderr
    assert res.returncode == 0, out
    summary = re.search(r'=+ (\d+) passed.* in [\d.]+s', out)
    assert summary and int(summary.group(1)) >= 10, out
    assert ' failed' not in out and ' error' not in out.lower().split('=====')[-1], out
