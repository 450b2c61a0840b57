"""limu_damping: adaptive robust damping of laser strapdown IMU errors (ROS 2 Jazzy, Python)."""
import os

# The filters multiply many small matrices: a threaded BLAS costs 10-25x more than one thread here.
# Set before numpy is first imported (the console scripts import this package first); users may
# override it in their environment.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

# Fast DDS heartbeats of 50 ms instead of 3 s (config/fastdds_live.xml), read when a process's first
# DDS participant is created: a lost or early sample is repaired within the secondary's imu_lag_s.
from limu_damping.params.dds_profile import use_package_dds_profile  # noqa: E402

use_package_dds_profile(os.environ)

__version__ = '0.1.0'
