"""limu_damping: adaptive robust damping of laser strapdown IMU errors (ROS 2 Jazzy, Python)."""
__version__ = '0.1.0'
