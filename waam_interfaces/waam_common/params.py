"""Parameters declared with types and ranges, validated once at start-up.

A node lists its parameters as `Param` entries. `declare_all` declares them with descriptors
(so `ros2 param describe` shows the range), checks the values loaded from YAML or the command
line, and raises `ParameterError` naming the parameter, the value and what is allowed. It also
refuses keys in the parameter file that the node does not know, which would otherwise be
silently ignored. Like the declared ones, `use_sim_time` (which rclpy declares for every
node) is fixed at start-up: a change at run time is refused, so that nobody can swap the
clock under a running node (its timers, its stamps, its watchdog).
"""
from dataclasses import dataclass
import math
from typing import Any, Optional, Sequence

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.parameter import Parameter

# Parameters every node accepts without declaring them itself.
_BUILTIN = {'use_sim_time', 'start_type_description_service'}


class ParameterError(Exception):
    """A parameter value is missing, of the wrong type, out of range or unknown."""


@dataclass(frozen=True)
class Param:
    """One declared parameter: default (whose Python type is the parameter type) and limits."""

    name: str
    default: Any
    description: str
    low: Optional[float] = None
    high: Optional[float] = None
    choices: Optional[Sequence[str]] = None

    def allowed(self) -> str:
        if self.choices is not None:
            return 'one of %s' % ', '.join(repr(c) for c in self.choices)
        if self.low is not None or self.high is not None:
            lo = '-inf' if self.low is None else repr(self.low)
            hi = 'inf' if self.high is None else repr(self.high)
            return '%s in [%s, %s]' % (_type_name(self.default), lo, hi)
        return _type_name(self.default)


def _type_name(value):
    if isinstance(value, bool):
        return 'bool'
    if isinstance(value, int):
        return 'integer'
    if isinstance(value, float):
        return 'double'
    if isinstance(value, str):
        return 'string'
    if isinstance(value, (list, tuple)):
        if value and isinstance(value[0], str):
            return 'string array'
        if value and isinstance(value[0], int) and not isinstance(value[0], bool):
            return 'integer array'
        return 'double array'
    return type(value).__name__


def _descriptor(p: Param) -> ParameterDescriptor:
    # Every parameter is read at start-up; none is re-applied while the node runs, so each
    # is read-only: `ros2 param set` is refused instead of answering "successful" for a
    # value the node never uses. Restart the node with the new value (YAML or -p).
    d = ParameterDescriptor(description=p.description, read_only=True)
    if p.low is not None and p.high is not None and not isinstance(p.default, bool):
        if isinstance(p.default, int):
            d.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high), step=0)]
        elif isinstance(p.default, float):
            d.floating_point_range = [FloatingPointRange(
                from_value=float(p.low), to_value=float(p.high), step=0.0)]
    if p.choices is not None:
        d.additional_constraints = 'one of: ' + ', '.join(p.choices)
    elif isinstance(p.default, (list, tuple)) and (p.low is not None or p.high is not None):
        d.additional_constraints = 'each element: ' + p.allowed().split(' in ', 1)[-1]
    return d


def _coerce(p: Param, value: Any) -> Any:
    """Return the value in the declared type or raise ParameterError."""
    want = p.default
    if isinstance(want, bool):
        if isinstance(value, bool):
            return value
    elif isinstance(want, int):
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif isinstance(want, float):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif isinstance(want, str):
        if isinstance(value, str):
            return value
    elif isinstance(want, (list, tuple)):
        if isinstance(value, (list, tuple)):
            elem = want[0] if want else 0.0
            try:
                return [_coerce(Param(p.name, elem, ''), v) for v in value]
            except ParameterError:
                pass
    raise ParameterError("parameter '%s': value %r has the wrong type; allowed: %s"
                         % (p.name, value, p.allowed()))


def _check(p: Param, value: Any) -> None:
    values = value if isinstance(value, (list, tuple)) else [value]
    for v in values:
        if isinstance(v, float) and not math.isfinite(v):
            raise ParameterError("parameter '%s': value %r is not finite; allowed: %s"
                                 % (p.name, value, p.allowed()))
        if p.choices is not None and v not in p.choices:
            raise ParameterError("parameter '%s': value %r is not allowed; allowed: %s"
                                 % (p.name, value, p.allowed()))
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            if (p.low is not None and v < p.low) or (p.high is not None and v > p.high):
                raise ParameterError("parameter '%s': value %r is out of range; allowed: %s"
                                     % (p.name, value, p.allowed()))


def checked_value(p: Param, value: Any) -> Any:
    """``value`` in the parameter's declared type, or ParameterError naming it and its range
    (the check `declare_all` makes, for tools that take node parameters off the graph)."""
    value = _coerce(p, value)
    _check(p, value)
    return value


FIXED_AT_START = ('use_sim_time',)


def _refuse_fixed(params) -> SetParametersResult:
    for p in params:
        if p.name in FIXED_AT_START:
            return SetParametersResult(
                successful=False, reason="parameter '%s' is fixed at start-up; restart the "
                'node with the new value (YAML or -p)' % p.name)
    return SetParametersResult(successful=True)


def declare_all(node, spec: Sequence[Param]) -> dict:
    """Declare and validate every parameter of `spec`; return {name: value}. From here on
    `use_sim_time` cannot be changed either (see FIXED_AT_START)."""
    overrides = dict(getattr(node, '_parameter_overrides', {}))
    known = {p.name for p in spec} | _BUILTIN
    unknown = sorted(k for k in overrides if k not in known and not k.startswith('qos_overrides.'))
    if unknown:
        raise ParameterError('unknown parameter(s) for node %s: %s; allowed: %s' % (
            node.get_name(), ', '.join(unknown), ', '.join(sorted(p.name for p in spec))))
    values = {}
    for p in spec:
        value = p.default
        if p.name in overrides:
            value = _coerce(p, overrides[p.name].value)
        else:
            value = _coerce(p, value)
        _check(p, value)
        if p.name in overrides:
            # Re-type the override (an integer written for a double is accepted).
            node._parameter_overrides[p.name] = Parameter(p.name, value=value)
        node.declare_parameter(p.name, value, _descriptor(p))
        values[p.name] = value
    # first in the chain: rclpy's time source never sees a refused change
    node.add_on_set_parameters_callback(_refuse_fixed)
    return values
