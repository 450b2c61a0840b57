"""Thin rclpy shells around the core: messages and parameters in, core calls, messages out."""
