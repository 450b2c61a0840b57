"""The ``limu-damping`` console script, its sub-commands, the demo and the kernel precompile step."""
