"""Parameter tables (name, default, range, description) shared by nodes, CLI and core."""
from .spec import ParameterError, ParamSpec, config_dir, load_yaml_params, resolve  # noqa: F401
