"""limu_damping: adaptive robust damping of laser strapdown IMU errors (ROS 2 Jazzy, Python)."""
import os

# The filters multiply many small matrices: a threaded BLAS costs 10-25x more than one thread here.
# Set before numpy is first imported (the console scripts import this package first); users may
# override it in their environment.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

__version__ = '0.1.0'
