"""The package's Fast DDS profile: 50 ms writer heartbeats, loaded by every process of the package
unless the user names a profile of their own (docs/nodes.md, QoS)."""
import os
import subprocess
import sys
import xml.etree.ElementTree as ET

from limu_damping.params.dds_profile import PROFILE_VARIABLES, dds_profile_path, use_package_dds_profile

NS = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def test_profile_is_a_default_writer_profile_with_a_50_ms_heartbeat():
    root = ET.parse(dds_profile_path()).getroot()
    writers = root.findall('f:profiles/f:data_writer', NS)
    assert len(writers) == 1 and writers[0].get('is_default_profile') == 'true'
    period = writers[0].find('f:times/f:heartbeatPeriod', NS)
    sec, nsec = int(period.find('f:sec', NS).text), int(period.find('f:nanosec', NS).text)
    assert sec * 10**9 + nsec == 50_000_000


def test_unset_variables_point_at_the_package_profile_and_a_users_profile_is_kept():
    env = use_package_dds_profile({})
    assert all(env[name] == str(dds_profile_path()) for name in PROFILE_VARIABLES)
    for name in PROFILE_VARIABLES:
        mine = {name: '/home/me/my_profile.xml'}
        assert use_package_dds_profile(dict(mine)) == mine


def test_importing_the_package_sets_it_before_any_participant():
    env = {k: v for k, v in os.environ.items() if k not in PROFILE_VARIABLES}
    out = subprocess.run([sys.executable, '-c', 'import os, limu_damping; '
                          f'print(os.environ[{PROFILE_VARIABLES[0]!r}])'],
                         env=env, capture_output=True, text=True, check=True).stdout.strip()
    assert out == str(dds_profile_path())
