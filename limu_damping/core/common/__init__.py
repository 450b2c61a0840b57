"""Shared by every level: Earth model, order-fixed sums, the Imu stream convention, robust updates,
burst logging."""
