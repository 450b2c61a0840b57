"""The package's Fast DDS profile for the live chain (``config/fastdds_live.xml``).

Fast DDS repairs a sample a reliable reader missed only at the writer's next heartbeat (3 s by
default); the profile makes it 50 ms, so that a GPS message dropped from a full queue or sent just
before its reader matched still reaches the secondary within its ``imu_lag_s``. It is a default:
a profile the user has chosen (either variable set) is left alone.
"""
from __future__ import annotations

from pathlib import Path
from typing import MutableMapping

from limu_damping.params.spec import config_dir

__all__ = ['PROFILE_VARIABLES', 'dds_profile_path', 'use_package_dds_profile']

#: Fast DDS 2.x (Jazzy) reads the first, 3.x the second
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def dds_profile_path() -> Path:
    """Path of ``config/fastdds_live.xml`` (installed share dir or source tree)."""
    return config_dir() / 'fastdds_live.xml'


def use_package_dds_profile(env: MutableMapping[str, str]) -> MutableMapping[str, str]:
    """Point ``env`` at the package's profile unless it names one already; returns ``env``."""
    if not any(env.get(name) for name in PROFILE_VARIABLES):
        path = str(dds_profile_path())
        for name in PROFILE_VARIABLES:
            env[name] = path
    return env
