"""A campaign SPEC (YAML) and its validation into a :class:`Plan` of runs.

The SPEC names scenarios, seeds and a grid of parameter settings (docs/campaigns.md describes every
key). Parameters are addressed by level, ``simulator.NAME``, ``primary.NAME`` or ``secondary.NAME``,
and validated here against the ParamSpec tables through the same functions the ``simulate`` and
``process`` commands use, so every bad value is refused before any run starts, with one line naming
it (:class:`SpecError`). A run's identity is a hash of its resolved parameters (every value of the
three levels after the package's YAML defaults, the seed included) and the processing options: the
ledger keys finished runs by it, so a re-run of the same SPEC resumes.
"""
from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml

from limu_damping.params.spec import ParameterError

__all__ = ['SpecError', 'Axis', 'Run', 'Plan', 'load_spec', 'plan_from_doc', 'LEVELS',
           'FIXED_COLUMNS', 'DEFAULT_SUMMARY_METRICS']

LEVELS = ('simulator', 'primary', 'secondary')
#: Columns of every results row besides the labels, parameters and metrics.
FIXED_COLUMNS = ('key', 'scenario', 'seed', 'status', 'error')
TOP_KEYS = ('name', 'description', 'scenarios', 'seeds', 'set', 'grid', 'process', 'summary')
#: ``process_bag`` options a SPEC may set, with their campaign defaults. The evaluation variants
#: (free-run, open-loop primary passes) triple the primary's work and feed only primary.* figures.
PROCESS_DEFAULTS = {'variants': False, 'calibration_s': 600.0, 'secondary': True}
DEFAULT_SUMMARY_METRICS = ('secondary.horizontal_rms_m', 'secondary.max_outage_drift_m',
                           'secondary.attitude_rms_deg[2]', 'secondary.anees',
                           'primary.angular_error_reduction')
#: Parameters a SPEC sets through its own keys, not as settings.
OWN_KEYS = {'simulator.scenario': 'scenarios', 'simulator.seed': 'seeds'}
_AXIS_NAME = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*$')


class SpecError(ParameterError):
    """The SPEC is unreadable or names an unknown or out-of-range parameter or scenario."""


@dataclass(frozen=True)
class Axis:
    """One dimension of the grid: a parameter with a list of values (``name`` = ``level.param``,
    column = the value) or a named axis whose labels each stand for a set of settings (column =
    the label)."""

    name: str
    labels: tuple[str, ...]
    settings: tuple[dict, ...]
    is_parameter: bool

    def names(self) -> set[str]:
        """The parameters this axis sets."""
        return {n for s in self.settings for n in s}


@dataclass(frozen=True)
class Run:
    """One simulate -> process -> evaluate run of the plan."""

    index: int
    key: str
    seed: int
    labels: dict            # label column -> label (scenario, named axes)
    columns: dict           # level.param -> resolved value, for every parameter the SPEC addresses
    simulator: dict         # resolved simulator values (write_bag)
    process_overrides: dict  # primary.NAME / secondary.NAME -> value (process_bag overrides)


@dataclass(frozen=True)
class Plan:
    """The validated SPEC: every run in table order, and how the summary groups them."""

    name: str
    description: str
    source: str
    runs: tuple[Run, ...]
    label_columns: tuple[str, ...]
    parameter_columns: tuple[str, ...]
    axis_columns: tuple[str, ...]
    process: dict
    group_by: str | None
    summary_metrics: tuple[str, ...]

    @property
    def cell_columns(self) -> tuple[str, ...]:
        """Columns whose values make a cell of the summary (every axis but ``group_by``)."""
        return tuple(c for c in ('scenario',) + self.axis_columns if c != self.group_by)

    def describe(self, run: Run) -> str:
        """``scenario=vehicle mode=full secondary.filter_period_s=1.0 seed=3`` (for messages)."""
        parts = [f'{k}={v}' for k, v in run.labels.items()]
        parts += [f'{k}={_short(run.columns[k])}' for k in self.axis_columns if k in run.columns]
        return ' '.join(parts + [f'seed={run.seed}'])

    def unique_runs(self) -> list[Run]:
        """The first run of each key (a run shared by two grid blocks is computed once)."""
        seen, out = set(), []
        for r in self.runs:
            if r.key not in seen:
                seen.add(r.key)
                out.append(r)
        return out


def load_spec(path: str | Path) -> Plan:
    """Read and validate the SPEC file ``path`` (raises :class:`SpecError`, one line)."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise SpecError(f'cannot read campaign SPEC {path}: {exc.strerror or exc}') from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' (line {mark.line + 1})' if mark is not None else ''
        raise SpecError(f'campaign SPEC {path} is not valid YAML{where}: '
                        f'{getattr(exc, "problem", None) or exc}') from None
    try:
        return plan_from_doc(doc, source=str(path), default_name=path.stem)
    except SpecError as exc:
        raise SpecError(f'campaign SPEC {path}: {exc}') from None


def plan_from_doc(doc: Any, source: str = '<dict>', default_name: str = 'campaign') -> Plan:
    """Validate a SPEC document (the parsed YAML) into a :class:`Plan`."""
    if not isinstance(doc, dict):
        raise SpecError('the SPEC must be a mapping with at least scenarios and seeds')
    unknown = [k for k in doc if k not in TOP_KEYS]
    if unknown:
        raise SpecError(f'unknown key {unknown[0]!r}{_did_you_mean(unknown[0], TOP_KEYS)} '
                        f'(keys: {", ".join(TOP_KEYS)})')
    for key in ('scenarios', 'seeds'):
        if key not in doc:
            raise SpecError(f'missing key {key!r}')
    space = _ParameterSpace()
    scenarios = _scenarios(doc['scenarios'], space)
    seeds = _seeds(doc['seeds'], space)
    common = _settings(doc.get('set'), "'set'", space)
    blocks = _grid(doc.get('grid'), space)
    process = _process(doc.get('process'))
    label_columns, axis_columns, parameter_columns = _columns(scenarios, common, blocks)
    runs = _expand(scenarios, seeds, common, blocks, process, parameter_columns, space)
    group_by = _group_by(doc.get('summary'), blocks, label_columns, parameter_columns)
    metrics = _summary_metrics(doc.get('summary'))
    name = doc.get('name', default_name)
    if not isinstance(name, str) or not name.strip():
        raise SpecError(f"'name' must be a non-empty string, got {name!r}")
    description = doc.get('description', '')
    if not isinstance(description, str):
        raise SpecError("'description' must be a string")
    return Plan(name=name, description=description.strip(), source=source, runs=tuple(runs),
                label_columns=label_columns, parameter_columns=parameter_columns,
                axis_columns=axis_columns, process=process, group_by=group_by,
                summary_metrics=metrics)


# ----------------------------------------------------------------------------- parameters

class _ParameterSpace:
    """Resolution of each level's values through the commands' own functions, memoised (a campaign
    of thousands of runs has few distinct settings per level)."""

    def __init__(self):
        from limu_damping.offline.process import primary_values, secondary_values
        from limu_damping.offline.simulate import resolve_simulator_values
        self._resolvers = {'simulator': resolve_simulator_values,
                           'primary': lambda o: primary_values(None, o),
                           'secondary': lambda o: secondary_values(None, o)}
        self._values: dict = {}
        self._combined: set = set()
        self.names = {level: set(self.values(level, {})) for level in LEVELS}
        from limu_damping.params.simulator import SIMULATOR_SPECS
        self.scenarios = next(s for s in SIMULATOR_SPECS if s.name == 'scenario').choices

    def values(self, level: str, overrides: Mapping[str, Any]) -> dict:
        """Every value of ``level`` with ``overrides`` (names without the level), each in range."""
        token = (level, _canonical(overrides))
        if token not in self._values:
            self._values[token] = self._resolvers[level](dict(overrides))
        return dict(self._values[token])

    def resolve(self, level: str, overrides: Mapping[str, Any]) -> dict:
        """:meth:`values`, and the combination passes the cross-parameter rules (a run's whole
        set of overrides: one setting alone may need another, e.g. degree_min with degree_max)."""
        values = self.values(level, overrides)
        token = (level, _canonical(overrides))
        if token not in self._combined:
            _check_combination(level, values)
            self._combined.add(token)
        return values

    def check(self, name: Any, value: Any, where: str) -> None:
        """Refuse an unknown parameter or a value outside its range (one line naming it)."""
        if not isinstance(name, str) or name.partition('.')[0] not in LEVELS or '.' not in name:
            raise SpecError(f'{where}: parameter {name!r} must be addressed as simulator.NAME, '
                            'primary.NAME or secondary.NAME')
        if name in OWN_KEYS:
            raise SpecError(f'{where}: {name} is set by the SPEC key {OWN_KEYS[name]!r}, not as a '
                            'parameter')
        level, _, param = name.partition('.')
        if param not in self.names[level]:
            known = sorted(f'{level}.{p}' for p in self.names[level])
            raise SpecError(f"{where}: unknown parameter '{name}'{_did_you_mean(name, known)}")
        try:
            self.values(level, {param: value})
        except ParameterError as exc:
            raise SpecError(f'{where}: ' + str(exc).replace(f"parameter '{param}'",
                                                            f"parameter '{name}'")) from None


def _check_combination(level: str, values: dict) -> None:
    """The cross-parameter rules the per-parameter ranges cannot express (rates that must divide
    the IMU rate, degree_min <= degree_max, ...): the conversions the processors start from."""
    if level == 'simulator':
        from limu_damping.params.simulator import simulator_config as build
    elif level == 'primary':
        from limu_damping.offline.process import primary_config_of as build
    else:
        from limu_damping.offline.process import secondary_config_of as build
    build(values)


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(',', ':'), default=str)


def _did_you_mean(name: str, known) -> str:
    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.75)
    return f' (did you mean {close[0]}?)' if close else ''


def _short(v: Any) -> str:
    return json.dumps(v) if isinstance(v, (list, tuple)) else str(v)


def _settings(block: Any, where: str, space: _ParameterSpace) -> dict:
    """A mapping ``level.param -> value``, each validated."""
    if block is None:
        return {}
    if not isinstance(block, dict):
        raise SpecError(f'{where} must be a mapping of level.NAME: value, got {block!r}')
    for name, value in block.items():
        space.check(name, value, where)
    return dict(block)


# ----------------------------------------------------------------------------- SPEC sections

def _scenarios(items: Any, space: _ParameterSpace) -> list[tuple[str, dict]]:
    """``[(label, settings)]``; an item is a trajectory name or ``{name, scenario, set}``."""
    if isinstance(items, (str, dict)):
        items = [items]
    if not isinstance(items, list) or not items:
        raise SpecError("'scenarios' must be a non-empty list")
    out, labels = [], set()
    for i, item in enumerate(items):
        where = f'scenarios[{i}]'
        if isinstance(item, str):
            item = {'scenario': item}
        if not isinstance(item, dict):
            raise SpecError(f'{where} must be a trajectory name or a mapping with scenario and set')
        extra = [k for k in item if k not in ('name', 'scenario', 'set')]
        if extra:
            raise SpecError(f'{where}: unknown key {extra[0]!r} (keys: name, scenario, set)')
        scenario = item.get('scenario')
        if scenario not in space.scenarios:
            raise SpecError(f'{where}: unknown scenario {scenario!r} (known: '
                            f'{", ".join(space.scenarios)})')
        label = str(item.get('name', scenario))
        if label in labels:
            raise SpecError(f'{where}: scenario name {label!r} is used twice (give each a name)')
        labels.add(label)
        settings = _settings(item.get('set'), f'{where} ({label})', space)
        out.append((label, {'simulator.scenario': scenario, **settings}))
    return out


def _seeds(value: Any, space: _ParameterSpace) -> list[int]:
    """A list of seeds or ``{first: N, count: M}``."""
    if isinstance(value, dict):
        extra = [k for k in value if k not in ('first', 'count')]
        if extra or 'count' not in value:
            raise SpecError("'seeds' must be a list of integers or {first: N, count: M}")
        first, count = value.get('first', 1), value['count']
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (first, count)) \
                or count < 1:
            raise SpecError(f"'seeds': first and count must be integers, count >= 1, got {value!r}")
        value = list(range(first, first + count))
    if isinstance(value, int) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list) or not value:
        raise SpecError("'seeds' must be a non-empty list of integers or {first: N, count: M}")
    for s in value:
        if not isinstance(s, int) or isinstance(s, bool):
            raise SpecError(f"'seeds': {s!r} is not an integer")
        try:
            space.values('simulator', {'seed': s})
        except ParameterError as exc:
            raise SpecError(f"'seeds': {exc}") from None
    dup = sorted({s for s in value if value.count(s) > 1})
    if dup:
        raise SpecError(f"'seeds': seed {dup[0]} is listed twice")
    return list(value)


def _grid(grid: Any, space: _ParameterSpace) -> list[list[Axis]]:
    """Blocks of axes: one mapping is one cartesian product; a list of mappings is the union of
    their products."""
    if grid is None:
        return [[]]
    blocks = grid if isinstance(grid, list) else [grid]
    if not blocks:
        raise SpecError("'grid' is an empty list (leave it out for no grid)")
    out = []
    for b, block in enumerate(blocks):
        where = 'grid' if not isinstance(grid, list) else f'grid[{b}]'
        if not isinstance(block, dict):
            raise SpecError(f'{where} must be a mapping of axes')
        axes = [_axis(name, values, f'{where} axis {name!r}', space) for name, values in block.items()]
        for a, b2 in itertools.combinations(axes, 2):
            both = sorted(a.names() & b2.names())
            if both:
                raise SpecError(f"{where}: parameter '{both[0]}' is set by both axis {a.name!r} and "
                                f'axis {b2.name!r}')
        out.append(axes)
    return out


def _axis(name: Any, values: Any, where: str, space: _ParameterSpace) -> Axis:
    if isinstance(name, str) and '.' in name:
        if not isinstance(values, list) or not values:
            raise SpecError(f'{where}: a parameter axis takes a non-empty list of values')
        for v in values:
            space.check(name, v, where)
        labels = tuple(_short(v) for v in values)
        dup = sorted({x for x in labels if labels.count(x) > 1})
        if dup:
            raise SpecError(f'{where}: value {dup[0]} is listed twice')
        return Axis(name, labels, tuple({name: v} for v in values), True)
    if not isinstance(name, str) or not _AXIS_NAME.match(name) or name in FIXED_COLUMNS:
        raise SpecError(f'{where}: a named axis needs a plain name (letters, digits, _; not one of '
                        f'{", ".join(FIXED_COLUMNS)}); a parameter axis is level.NAME')
    if not isinstance(values, dict) or not values:
        raise SpecError(f'{where}: a named axis maps each label to its settings '
                        '(label: {level.NAME: value, ...})')
    labels, settings = [], []
    for label, block in values.items():
        labels.append(str(label))
        settings.append(_settings(block, f'{where} label {label!r}', space))
    return Axis(name, tuple(labels), tuple(settings), False)


def _process(block: Any) -> dict:
    out = dict(PROCESS_DEFAULTS)
    if block is None:
        return out
    if not isinstance(block, dict):
        raise SpecError("'process' must be a mapping")
    for k, v in block.items():
        if k not in PROCESS_DEFAULTS:
            raise SpecError(f"'process': unknown key {k!r} (keys: {', '.join(PROCESS_DEFAULTS)})")
        if k == 'calibration_s':
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise SpecError(f"'process': calibration_s must be a number > 0, got {v!r}")
            v = float(v)
        elif not isinstance(v, bool):
            raise SpecError(f"'process': {k} must be true or false, got {v!r}")
        out[k] = v
    return out


def _columns(scenarios, common, blocks) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """Label columns (scenario + named axes), axis columns (every axis, SPEC order) and parameter
    columns (every parameter the SPEC addresses, first mention first)."""
    labels, axes, params = ['scenario'], [], []

    def add(seq, name):
        if name not in seq:
            seq.append(name)
    for _, settings in scenarios:
        for n in settings:
            add(params, n)
    for n in common:
        add(params, n)
    for block in blocks:
        for axis in block:
            add(axes, axis.name)
            if not axis.is_parameter:
                add(labels, axis.name)
            for s in axis.settings:
                for n in s:
                    add(params, n)
    return tuple(labels), tuple(axes), tuple(params)


def _expand(scenarios, seeds, common, blocks, process, parameter_columns, space) -> list[Run]:
    """Every run: blocks x scenarios x axis products (first axis slowest) x seeds (fastest)."""
    runs: list[Run] = []
    for block in blocks:
        for (label, scen_settings), combo in itertools.product(
                scenarios, itertools.product(*[range(len(a.labels)) for a in block])):
            settings = {**common, **scen_settings}
            labels, where = {'scenario': label}, [f'scenario={label}']
            for axis, i in zip(block, combo):
                settings.update(axis.settings[i])
                where.append(f'{axis.name}={axis.labels[i]}')
                if not axis.is_parameter:
                    labels[axis.name] = axis.labels[i]
            per_level = {lv: {} for lv in LEVELS}
            for name, value in settings.items():
                level, _, param = name.partition('.')
                per_level[level][param] = value
            try:
                resolved = {lv: space.resolve(lv, per_level[lv]) for lv in LEVELS}
            except ParameterError as exc:
                raise SpecError(f'run {" ".join(where)}: {exc}') from None
            process_overrides = {f'{lv}.{p}': v for lv in ('primary', 'secondary')
                                 for p, v in per_level[lv].items()}
            for seed in seeds:
                sim = dict(resolved['simulator'], seed=seed)
                doc = {'simulator': sim, 'primary': resolved['primary'],
                       'secondary': resolved['secondary'], 'process': process}
                key = hashlib.sha256(_canonical(doc).encode()).hexdigest()[:16]
                columns = {}
                for name in parameter_columns:
                    level, _, param = name.partition('.')
                    columns[name] = (sim if level == 'simulator' else resolved[level])[param]
                runs.append(Run(index=len(runs), key=key, seed=seed, labels=dict(labels),
                                columns=columns, simulator=sim,
                                process_overrides=dict(process_overrides)))
    return runs


def _group_by(summary, blocks, label_columns, parameter_columns) -> str | None:
    """The column whose values get one box each: ``summary.group_by``, else the axis that sets
    the damping mode."""
    if isinstance(summary, dict) and summary.get('group_by') is not None:
        g = summary['group_by']
        if g not in label_columns + parameter_columns:
            raise SpecError(f"'summary': group_by {g!r} is neither a named axis nor a parameter the "
                            'SPEC sets')
        return g
    for block in blocks:
        for axis in block:
            if 'secondary.damping_mode' in axis.names():
                return axis.name
    return 'secondary.damping_mode' if 'secondary.damping_mode' in parameter_columns else None


def _summary_metrics(summary) -> tuple[str, ...]:
    if summary is None:
        return DEFAULT_SUMMARY_METRICS
    if not isinstance(summary, dict):
        raise SpecError("'summary' must be a mapping (metrics, group_by)")
    extra = [k for k in summary if k not in ('metrics', 'group_by')]
    if extra:
        raise SpecError(f"'summary': unknown key {extra[0]!r} (keys: metrics, group_by)")
    metrics = summary.get('metrics', list(DEFAULT_SUMMARY_METRICS))
    if not isinstance(metrics, list) or not metrics or not all(isinstance(m, str) for m in metrics):
        raise SpecError("'summary': metrics must be a non-empty list of metric column names")
    return tuple(metrics)
