"""Test environment: DDS confined to this machine, a domain and a log folder of this run's own."""
import os
import random
import tempfile

import pytest

# Set at import time so that every rclpy context and every child process of the run inherits them.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.Random(os.getpid()).randint(1, 100)))
os.environ['ROS_LOG_DIR'] = tempfile.mkdtemp(prefix='limu_test_roslog_')
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
os.environ['MPLBACKEND'] = 'Agg'
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')


@pytest.fixture
def ros_env():
    """Environment for a child process that joins this run's DDS domain."""
    env = dict(os.environ)
    return env


@pytest.fixture
def rng():
    import numpy as np
    return np.random.default_rng(12345)
