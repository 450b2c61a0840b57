"""Primary processing of the three gyro channels: classification, Gram smoothing, drift filters, epochs."""
