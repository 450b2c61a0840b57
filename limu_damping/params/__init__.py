"""Parameter tables (name, default, range, description) shared by nodes, CLI and core."""
from .spec import ParamSpec, ParameterError, config_dir, load_yaml_params, resolve  # noqa: F401
