"""Sub-commands of the ``limu-damping`` console script, one module each."""
