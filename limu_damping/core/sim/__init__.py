"""The LIMU and GPS simulator: trajectories, sensor error models, GPS receiver model, fault injection."""
