"""sensor_msgs/msg/Imu in its CDR serialization: bulk numpy codec and per-message wire view."""
