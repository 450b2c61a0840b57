"""Secondary processing: SINS mechanization, alignment, error model, error-state filter, damping."""
