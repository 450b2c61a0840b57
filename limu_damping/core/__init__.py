"""Pure algorithms (numpy/scipy only, never rclpy): earth model, sensors, filters, evaluation."""
