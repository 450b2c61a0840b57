<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>limu_damping</name>
  <version>0.1.0</version>
  <description>
    Adaptive robust damping of laser strapdown IMU (LIMU) errors: a 1 kHz ring-laser-gyro IMU and GPS
    simulator, primary processing (adaptive Chebyshev/Gram smoothing, robust Kalman drift estimation and
    damping) and secondary processing (SINS/GPS robust error-state EKF with closed-loop adaptive damping).
  </description>
  <maintainer email="limu-damping@example.com">limu_damping developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- Not in rosdep's default keys: install with pip (see README). -->
  <!-- rosbags, pymap3d, allantools, dask + distributed (>= 2023.12), pyarrow (>= 14);
       numba optional (compiled primary loops, numpy fallback) -->

  <test_depend>python3-pytest</test_depend>
  <!-- The lint test runs ruff (ruff.toml; pinned in requirements.txt): no rosdep key, pip. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
