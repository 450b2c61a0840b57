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

  <!-- ROS packages the code imports (test/test_package.py compares this list with the imports). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- launch/pipeline.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- only with the secondary's publish_tf: true (without it the node warns and publishes no /tf) -->
  <exec_depend>tf2_ros</exec_depend>
  <!-- Python libraries: the minimum is Ubuntu 24.04's (Jazzy's platform) version. -->
  <exec_depend version_gte="1.26.4">python3-numpy</exec_depend>
  <exec_depend version_gte="1.11.4">python3-scipy</exec_depend>
  <exec_depend version_gte="6.0.1">python3-yaml</exec_depend>
  <exec_depend version_gte="3.6.3">python3-matplotlib</exec_depend>
  <exec_depend version_gte="4.66.2">python3-tqdm</exec_depend>
  <!-- Not in rosdep's default keys: install with pip into a venv (docs/jazzy.md). -->
  <!-- pip-only: rosbags>=0.11.9 pymap3d>=3.2.0 allantools>=2024.6 -->
  <!-- pip-only, the campaign runner: dask>=2023.12.1 distributed>=2023.12.1 pyarrow>=14.0.2 -->
  <!-- pip-only, optional: numba>=0.59.1 (compiled primary loops; numpy fallback without it) -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- The lint test runs ruff (ruff.toml; pinned in requirements.txt): no rosdep key, pip. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
