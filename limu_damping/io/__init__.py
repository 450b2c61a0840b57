"""rosbag2 input/output through rosbags (no ROS graph needed)."""
