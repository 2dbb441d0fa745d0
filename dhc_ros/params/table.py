"""One definition of a node's parameters, without ROS: name, type, default, range, text.

Each node has one ParamTable (dhc_ros/params/<node>.py). From it:
- the node declares its parameters with descriptors (dhc_ros/nodes/ros_params.py),
- `validate` checks values exactly as rclpy checks a declared parameter (type, inclusive range
  with rclpy's tolerance, integer step, read-only) plus what a descriptor cannot say (choices,
  array length and element bounds), so a value is refused or accepted the same way at start,
  through the parameter service and by `dhc bag process`,
- config/*.yaml and the docs' parameter tables are checked against it (test/params/).

A range is inclusive, as rclpy's are: a bound that must be excluded ("> 0") is written as the
smallest value that makes sense (1e-6 s, 0.001 m/s) and documented as such.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

__all__ = ['Param', 'ParamTable', 'ParameterError', 'type_name']

# rclpy.node.Node.PARAM_REL_TOL: a float within this relative distance of a bound is accepted.
REL_TOL = 1e-6


class ParameterError(ValueError):
    """A parameter value that its node refuses; the message names the parameter."""


def type_name(value) -> str:
    """The ROS parameter type of a Python value ('double', 'integer array', ...).

    Arrays may be lists, tuples, or what rclpy hands over for a value that came through the
    parameter service (array.array, numpy arrays): their elements decide.
    """
    if hasattr(value, 'tolist') and not isinstance(value, (bool, int, float, str)):
        value = value.tolist()
    if isinstance(value, bool):
        return 'bool'
    if isinstance(value, int):
        return 'integer'
    if isinstance(value, float):
        return 'double'
    if isinstance(value, str):
        return 'string'
    if isinstance(value, (list, tuple)):
        kinds = {type_name(x) for x in value}
        if not kinds:
            return 'empty array'
        return f'{kinds.pop()} array' if len(kinds) == 1 else 'mixed array'
    return type(value).__name__


@dataclass(frozen=True)
class Param:
    """One parameter.

    Attributes:
        name: the ROS parameter name.
        default: the default value; its type is the parameter's type (1.0 for a double).
        description: one line for the descriptor and the docs, with the unit.
        low, high: inclusive bounds of a number, or of each element of a number array.
        step: integer step from `low` (2 with an odd low: odd values only); 0 for any.
        choices: the accepted strings of a string parameter.
        length: the exact length of an array parameter.
        read_only: read at start only (a change through the parameter service is refused).
    """

    name: str
    default: object
    description: str
    low: float | int | None = None
    high: float | int | None = None
    step: int = 0
    choices: tuple[str, ...] = ()
    length: int | None = None
    read_only: bool = False

    def __post_init__(self):
        if isinstance(self.default, list):
            object.__setattr__(self, 'default', tuple(self.default))
        problem = self.problem(self.default)
        if problem:
            raise ValueError(f'the default of {self.name} is refused by its own table: {problem}')

    @property
    def type(self) -> str:
        """ROS parameter type, from the default."""
        return type_name(self.default)

    @property
    def is_array(self) -> bool:
        return isinstance(self.default, tuple)

    def constraints(self) -> str:
        """What a descriptor's additional_constraints and the docs say beyond the range."""
        parts = []
        if self.choices:
            parts.append('one of: ' + ', '.join(self.choices))
        if self.length is not None:
            parts.append(f'{self.length} elements')
        if self.is_array and (self.low is not None or self.high is not None):
            parts.append('each in ' + self.range_text())
        if self.step:
            parts.append(f'in steps of {self.step} from {self.low}')
        return '; '.join(parts)

    def range_text(self) -> str:
        """The inclusive bounds as text, '' if there are none."""
        if self.low is None and self.high is None:
            return ''
        lo = '-inf' if self.low is None else repr(self.low)
        hi = 'inf' if self.high is None else repr(self.high)
        return f'[{lo}, {hi}]'

    def _in_range(self, v) -> bool:
        if isinstance(v, float):
            if not math.isfinite(v):
                return False
            for bound in (self.low, self.high):
                if bound is not None and math.isclose(v, bound, rel_tol=REL_TOL):
                    return True
        elif v in (self.low, self.high):
            return True
        if self.low is not None and not v > self.low:
            return False
        if self.high is not None and not v < self.high:
            return False
        return not (self.step and (v - self.low) % self.step != 0)

    def problem(self, value) -> str | None:
        """Why this node refuses `value` for the parameter (naming it), or None."""
        want, got = self.type, type_name(value)
        if want != got and not (got == 'empty array' and want.endswith('array')):
            hint = ' (YAML doubles need a decimal point, e.g. 1.0)' if want.startswith('double') else ''
            return f'parameter {self.name} must be {want}, got {got} {value!r}{hint}'
        if self.choices and value not in self.choices:
            return f'parameter {self.name} must be one of {", ".join(self.choices)}, got {value!r}'
        if self.is_array:
            if self.length is not None and len(value) != self.length:
                return (f'parameter {self.name} must have {self.length} elements, '
                        f'got {len(value)}: {list(value)}')
            bad = [v for v in value if isinstance(v, (int, float)) and not self._in_range(v)]
            if bad:
                return f'parameter {self.name}: elements must be in {self.range_text()}, got {list(value)}'
            return None
        if isinstance(value, (int, float)) and not isinstance(value, bool) and not self._in_range(value):
            rule = self.range_text() + (f' in steps of {self.step}' if self.step else '')
            return f'parameter {self.name} must be in {rule}, got {value!r}'
        return None


@dataclass(frozen=True)
class ParamTable:
    """A node's parameters, and the rules between them.

    Attributes:
        node: the node's default name.
        params: the parameters, in declaration (and documentation) order.
        rules: checks of several parameters together; each takes the name -> value mapping
            and returns why it is refused (naming the parameters) or None.
    """

    node: str
    params: tuple[Param, ...]
    rules: tuple[Callable[[Mapping], str | None], ...] = field(default=())

    def __post_init__(self):
        names = [p.name for p in self.params]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f'{self.node}: parameters defined twice: {sorted(dup)}')

    def __getitem__(self, name: str) -> Param:
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.params]

    def defaults(self) -> dict:
        """Name -> default value (arrays as lists, as rclpy gives them)."""
        return {p.name: list(p.default) if p.is_array else p.default for p in self.params}

    def validate(self, values: Mapping) -> dict:
        """Check a complete name -> value mapping; returns it as a dict.

        Raises:
            ParameterError: the first parameter (in table order) or rule that refuses a value.
        """
        missing = [n for n in self.names if n not in values]
        if missing:
            raise ParameterError(f'{self.node}: missing parameters {missing}')
        for p in self.params:
            problem = p.problem(values[p.name])
            if problem:
                raise ParameterError(problem)
        for rule in self.rules:
            problem = rule(values)
            if problem:
                raise ParameterError(problem)
        return dict(values)

    def resolve(self, overrides: Mapping) -> dict:
        """Defaults overridden by `overrides` (a parameter file's values), validated.

        Names the node does not declare are ignored, as rclpy ignores them.
        """
        values = self.defaults()
        values.update({k: v for k, v in overrides.items() if k in values})
        return self.validate(values)

    def markdown(self) -> str:
        """The docs' parameter table (generated; test/params checks the docs hold it)."""
        rows = ['| parameter | type | default | range / choices | run time | description |',
                '| --- | --- | --- | --- | --- | --- |']
        for p in self.params:
            default = list(p.default) if p.is_array else p.default
            text = ' '.join(x for x in (p.range_text() if not p.is_array else '', p.constraints()) if x)
            rows.append(f'| `{p.name}` | {p.type} | `{default!r}` | {text} | '
                        f'{"no" if p.read_only else "yes"} | {p.description} |')
        return '\n'.join(rows)
