"""Parameter specifications shared by nodes, the CLI and the core config structs.

One table per component (``SIMULATOR_SPECS``, ...) lists every parameter with its default, unit-bearing
name, description and allowed range. The same table

* declares ROS parameters with descriptors in the nodes (:mod:`limu_damping.nodes.common`),
* validates values from YAML files, the command line or ``ros2 param set``,
* feeds the frozen configuration each table module builds for the pure core (``primary_config``,
  ``simulator_config``, ...; no rclpy here).

A bad value raises :class:`ParameterError` whose message names the parameter and the allowed range.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from limu_damping.params.exit_codes import BadInputError


class ParameterError(BadInputError):
    """A parameter value is missing, of the wrong type or out of range."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (with units where it has any), default, meaning and allowed values.

    ``low``/``high`` bound numbers (inclusive unless ``low_open``/``high_open``); ``choices`` bounds
    strings; ``read_only`` parameters cannot change after start-up.
    """

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None
    read_only: bool = True

    @property
    def kind(self) -> type:
        """Python type of the parameter (bool, int, float, str or list)."""
        if isinstance(self.default, bool):
            return bool
        if isinstance(self.default, (list, tuple)):
            return list
        return type(self.default)

    def range_text(self) -> str:
        """Human-readable allowed range, used in error messages and descriptors."""
        if self.choices is not None:
            return 'one of ' + ', '.join(repr(c) for c in self.choices)
        if self.low is None and self.high is None:
            return 'any ' + self.kind.__name__
        lo = '-inf' if self.low is None else repr(self.low)
        hi = 'inf' if self.high is None else repr(self.high)
        return ('(' if self.low_open else '[') + lo + ', ' + hi + (')' if self.high_open else ']')

    def validate(self, value: Any) -> Any:
        """Return ``value`` coerced to the parameter's type, or raise :class:`ParameterError`."""
        kind = self.kind
        where = f"parameter '{self.name}'"
        if kind is bool:
            if not isinstance(value, bool):
                raise ParameterError(f'{where} must be a bool, got {value!r}')
            return value
        if kind is str:
            if not isinstance(value, str):
                raise ParameterError(f'{where} must be a string, got {value!r}')
            if self.choices is not None and value not in self.choices:
                raise ParameterError(f'{where} = {value!r} is not {self.range_text()}')
            return value
        if kind is list:
            if not isinstance(value, (list, tuple)):
                raise ParameterError(f'{where} must be a list, got {value!r}')
            out = [self._number(v, float, where) for v in value]
            if self.default and len(out) != len(self.default):
                raise ParameterError(f'{where} must have {len(self.default)} elements, got {len(out)}')
            for v in out:
                self._check_range(v, where)
            return out
        number = self._number(value, kind, where)
        self._check_range(number, where)
        return number

    @staticmethod
    def _number(value: Any, kind: type, where: str) -> float | int:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f'{where} must be a number, got {value!r}')
        if kind is int:
            if isinstance(value, float) and not value.is_integer():
                raise ParameterError(f'{where} must be an integer, got {value!r}')
            return int(value)
        value = float(value)
        if not math.isfinite(value):
            raise ParameterError(f'{where} must be finite, got {value!r}')
        return value

    def _check_range(self, v: float, where: str) -> None:
        bad = ((self.low is not None and (v < self.low or (self.low_open and v == self.low)))
               or (self.high is not None and (v > self.high or (self.high_open and v == self.high))))
        if bad:
            raise ParameterError(f'{where} = {v!r} is outside {self.range_text()}')


def spec_table(specs: Iterable[ParamSpec]) -> dict[str, ParamSpec]:
    """Index specs by name, refusing duplicates."""
    table: dict[str, ParamSpec] = {}
    for s in specs:
        if s.name in table:
            raise ValueError(f'duplicate parameter spec {s.name!r}')
        table[s.name] = s
    return table


def resolve(specs: Sequence[ParamSpec], overrides: Mapping[str, Any] | None = None,
            *, strict: bool = True) -> dict[str, Any]:
    """Defaults updated by ``overrides``, every value validated.

    Unknown names raise :class:`ParameterError` when ``strict`` (a typo in a YAML file must not be
    silently ignored).
    """
    table = spec_table(specs)
    values = {name: s.default for name, s in table.items()}
    for name, value in (overrides or {}).items():
        if name not in table:
            if strict:
                known = ', '.join(sorted(table))
                raise ParameterError(f"unknown parameter '{name}' (known: {known})")
            continue
        values[name] = value
    return {name: table[name].validate(v) for name, v in values.items()}


def load_yaml_params(path: str | Path, node_name: str) -> dict[str, Any]:
    """The parameters for ``node_name`` in a ROS 2 parameter file (``yaml.safe_load``).

    Sections apply by the last token of their node pattern (``/**``, ``node_name``,
    ``/**/node_name``, ``/ns/node_name``; see :mod:`limu_damping.params.files`). Nested dicts are
    flattened with dots, as ROS does. A missing or malformed file raises :class:`ParameterError`
    with one line naming it.
    """
    from limu_damping.params.files import read_params_file
    return read_params_file(path).parameters_for_name(node_name)


def config_dir() -> Path:
    """The package's ``config/`` folder: installed share dir on a ROS machine, else the source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory
        share = Path(get_package_share_directory('limu_damping')) / 'config'
        if share.is_dir():
            return share
    except Exception:  # noqa: BLE001 - not installed through ament: fall back to the source tree
        pass
    return Path(__file__).resolve().parents[2] / 'config'


#: Parameters every ROS node has; tolerated in parameter files, ignored by the core.
ROS_OWN_PARAMS = ('use_sim_time', 'start_type_description_service')


def load_params(specs: Sequence[ParamSpec], node_name: str, config_file: str | None = None,
                params_file: str | Path | None = None,
                overrides: Mapping[str, Any] | None = None,
                ignore: Sequence[str] = ()) -> dict[str, Any]:
    """Resolved values for an offline tool, layered as a node would see them.

    Defaults of ``specs`` <- the package's ``config/<config_file>`` <- ``params_file`` <- ``overrides``;
    topic parameters as the bag names them (:func:`limu_damping.params.topics.bag_name`).
    Unknown names raise :class:`ParameterError` (a typo must not pass silently), except ``ignore``
    and the processing nodes' lifetime (:mod:`limu_damping.params.lifetime`): parameters of the
    node that the tool has no use for.
    """
    from limu_damping.params.files import check_sections_known, read_params_file
    from limu_damping.params.lifetime import LIFETIME_SPECS
    from limu_damping.params.topics import bag_names

    merged: dict[str, Any] = {}
    if config_file:
        path = config_dir() / config_file
        if path.is_file():
            merged.update(load_yaml_params(path, node_name))
    explicit: dict[str, Any] = {}
    if params_file:
        user = read_params_file(params_file)
        check_sections_known(user)
        explicit.update(user.parameters_for_name(node_name))
    explicit.update(overrides or {})
    merged.update(with_profile(spec_table(specs), node_name, merged, explicit))
    merged.update(explicit)
    for name in (*ROS_OWN_PARAMS, *ignore, *(s.name for s in LIFETIME_SPECS)):
        merged.pop(name, None)
    # a relative topic name is a node's; in a bag it has the package's layout (/limu/imu/raw)
    return bag_names(resolve(specs, merged))


def with_profile(table: Mapping[str, ParamSpec], node_name: str, defaults: Mapping[str, Any],
                 explicit: Mapping[str, Any]) -> dict[str, Any]:
    """The values the sensor profile gives ``node_name`` (:mod:`limu_damping.params.profiles`),
    layered between the ``defaults`` (tables, shipped config file) and the ``explicit`` values (a
    user's file, ``-p``, ``--set``) that override it; {} for a table without ``sensor_profile``."""
    from limu_damping.params.profiles import PROFILE_PARAM, profile_overlay
    spec = table.get(PROFILE_PARAM)
    if spec is None:
        return {}
    name = spec.validate(explicit.get(PROFILE_PARAM, defaults.get(PROFILE_PARAM, spec.default)))
    overlay = profile_overlay(name, node_name, table, explicit)
    overlay[PROFILE_PARAM] = name
    return overlay


def specs_with_yaml_defaults(specs: Sequence[ParamSpec], node_name: str, config_file: str,
                             explicit: Mapping[str, Any] | None = None) -> tuple[ParamSpec, ...]:
    """``specs`` with their defaults replaced by the validated values of the package's YAML file,
    then by the sensor profile's (:func:`with_profile`; ``explicit``: the node's parameter overrides,
    which choose the profile and win over it).

    So a node started without ``--params-file`` runs with ``config/<config_file>``, like the offline
    tools (:func:`load_params`). A missing file leaves the spec defaults.
    """
    from dataclasses import replace

    path = config_dir() / config_file
    defaults = load_yaml_params(path, node_name) if path.is_file() else {}
    for name in ROS_OWN_PARAMS:
        defaults.pop(name, None)
    table = spec_table(specs)
    unknown = sorted(set(defaults) - set(table))
    if unknown:
        raise ParameterError(f"unknown parameter '{unknown[0]}' in {path}")
    defaults.update(with_profile(table, node_name, defaults, explicit or {}))
    return tuple(replace(s, default=s.validate(defaults[s.name])) if s.name in defaults else s
                 for s in specs)


def select_values(specs: Sequence[ParamSpec], values: Mapping[str, Any]) -> dict[str, Any]:
    """The entries of ``values`` that ``specs`` name (a node's values span several tables)."""
    names = {s.name for s in specs}
    return {k: v for k, v in values.items() if k in names}
