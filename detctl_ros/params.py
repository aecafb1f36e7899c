"""Node parameters from one table per node, read into one typed object.

In the spirit of generate_parameter_library: each node lists its parameters once, as `Param`s (name, default,
description, read-only, range or choices; the type is the default's), in a `ParamTable`. The table

- declares them on the node with full ParameterDescriptors (type, description, read_only, integer or floating
  point range, additional_constraints naming the choices), so `ros2 param describe` tells what the docs say;
- refuses a value outside its choices or range with a reason (a `ros2 param set` gets it back; at start it is
  a `ParamError`, which the node's main turns into one error line and exit status 2), never a crash;
- reads every value into one frozen dataclass (`table.Values`, attributes by parameter name) that the node
  passes around instead of asking get_parameter, and gives the updated object after an accepted change;
- writes the docs' parameter tables (scripts/param_table.py).

The tables are plain data (detctl_ros/*_params.py); only `declare`, `bind` and `read` touch a node, and they
import ROS lazily, so the tables and their checks are importable and testable without ROS.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Iterable, Mapping

# the docs' and descriptors' name of each value type (ROS 2 parameter types)
SCALARS = {bool: 'bool', int: 'integer', float: 'double', str: 'string'}
ROS_TYPES = {'bool': 'PARAMETER_BOOL', 'integer': 'PARAMETER_INTEGER', 'double': 'PARAMETER_DOUBLE',
             'string': 'PARAMETER_STRING', 'bool[]': 'PARAMETER_BOOL_ARRAY',
             'integer[]': 'PARAMETER_INTEGER_ARRAY', 'double[]': 'PARAMETER_DOUBLE_ARRAY',
             'string[]': 'PARAMETER_STRING_ARRAY'}
PY_TYPES = {'bool': bool, 'integer': int, 'double': float, 'string': str}


class ParamError(ValueError):
    """A parameter value the node cannot start with (outside its choices or range, or of the wrong type)."""


def _type_of(value) -> str:
    if isinstance(value, (list, tuple)):
        if not value:
            raise ValueError('an array default needs one element to say its type (e.g. [\'\'])')
        kinds = {_type_of(v) for v in value}
        if len(kinds) != 1:
            raise ValueError('array default %r mixes types' % (value,))
        return kinds.pop() + '[]'
    for py, name in SCALARS.items():  # bool before int: True is an int too
        if type(value) is py:
            return name
    raise ValueError('a parameter default must be a bool, int, float, str or a list of one of them, not %r'
                     % (value,))


def _quote(choice) -> str:
    return "'%s'" % choice if isinstance(choice, str) else repr(choice)


@dataclasses.dataclass(frozen=True)
class Param:
    """One parameter. range = (low, high), both included, None for no bound on that side (numbers only);
    choices = the values allowed (scalars only); default_doc = how the docs show a default that is only
    known at start (the node passes it to `declare`)."""
    name: str
    default: Any
    description: str
    read_only: bool = False
    range: tuple | None = None
    choices: tuple = ()
    default_doc: str = ''

    def __post_init__(self):
        if not self.description:
            raise ValueError('parameter %s has no description' % self.name)
        t = _type_of(self.default)
        if self.range is not None and t not in ('integer', 'double'):
            raise ValueError('parameter %s: a range needs a number, not a %s' % (self.name, t))
        if self.choices and t.endswith('[]'):
            raise ValueError('parameter %s: choices need a scalar, not a %s' % (self.name, t))
        if self.choices and self.default not in self.choices:
            raise ValueError('parameter %s: its default %r is not one of its choices' % (self.name, self.default))
        if self.range is not None and self.problem(self.default):
            raise ValueError('parameter %s: %s' % (self.name, self.problem(self.default)))

    @property
    def type(self) -> str:
        """'bool', 'integer', 'double', 'string', or one of them with [] (an array)."""
        return _type_of(self.default)

    def problem(self, value) -> str | None:
        """Why `value` is refused (outside the choices or range), or None."""
        if self.choices and value not in self.choices:
            if len(self.choices) == 2:
                allowed = '%s or %s' % tuple(_quote(c) for c in self.choices)
            else:
                allowed = 'one of %s' % ', '.join(_quote(c) for c in self.choices)
            return '%s must be %s, got %s' % (self.name, allowed, _quote(value))
        if self.range is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
            low, high = self.range
            if (low is not None and value < low) or (high is not None and value > high) or value != value:
                return '%s must be %s, got %r' % (self.name, self.range_text(), value)
        return None

    def range_text(self) -> str:
        """The range as the docs and refusals say it: '[0, 3600]', '>= 0', '<= 1'."""
        low, high = self.range
        if low is not None and high is not None:
            return '[%g, %g]' % (low, high)
        return '>= %g' % low if low is not None else '<= %g' % high

    def constraints(self) -> str:
        """The descriptor's additional_constraints: what `ros2 param describe` shows of the rules."""
        if self.choices:
            return 'one of ' + ', '.join(_quote(c) for c in self.choices)
        return ''

    def typed(self, value):
        """A value as the typed object holds it: arrays as tuples of the element type."""
        t = self.type
        if t.endswith('[]'):
            el = PY_TYPES[t[:-2]]
            return tuple(el(v) for v in value)
        return PY_TYPES[t](value)

    def descriptor(self):
        """The rcl_interfaces ParameterDescriptor (ROS imported here only)."""
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
        d = ParameterDescriptor(name=self.name, type=getattr(ParameterType, ROS_TYPES[self.type]),
                                description=self.description, read_only=self.read_only,
                                additional_constraints=self.constraints())
        if self.range is not None:
            low, high = self.range
            if self.type == 'integer':
                d.integer_range = [IntegerRange(from_value=-2 ** 63 if low is None else int(low),
                                                to_value=2 ** 63 - 1 if high is None else int(high))]
            else:
                d.floating_point_range = [FloatingPointRange(from_value=-math.inf if low is None else float(low),
                                                             to_value=math.inf if high is None else float(high))]
        return d


class ParamTable:
    """A node's parameters, in declaration order, and the typed object their values are read into."""

    def __init__(self, node: str, params: Iterable[Param]):
        self.node = node
        self.params = tuple(params)
        self.by_name = {p.name: p for p in self.params}
        if len(self.by_name) != len(self.params):
            raise ValueError('%s: a parameter is listed twice' % node)
        # the typed object: one field per parameter, of its type (arrays as tuples)
        fields = [(p.name, tuple if p.type.endswith('[]') else PY_TYPES[p.type]) for p in self.params]
        self.Values = dataclasses.make_dataclass(
            ''.join(w.capitalize() for w in node.split('_')) + 'Params', fields, frozen=True)
        self.Values.__doc__ = 'The parameters of %s, read at once (detctl_ros.params).' % node

    def __iter__(self):
        return iter(self.params)

    def __getitem__(self, name) -> Param:
        return self.by_name[name]

    @property
    def names(self):
        return [p.name for p in self.params]

    # ------------------------------------------------------------------ pure
    def refusal(self, changes) -> str | None:
        """The reason a set of (name, value) changes is refused (choices, ranges), or None. Names not in the
        table are left to whoever declared them."""
        probs = [self.by_name[n].problem(v) for n, v in _pairs(changes) if n in self.by_name]
        probs = [p for p in probs if p]
        return '; '.join(probs) or None

    def values(self, raw: Mapping[str, Any]):
        """The typed object from {name: value} (every name of the table); ParamError if any is refused."""
        missing = [n for n in self.names if n not in raw]
        if missing:
            raise ParamError('%s: parameters not given: %s' % (self.node, ', '.join(missing)))
        why = self.refusal((n, raw[n]) for n in self.names)
        if why:
            raise ParamError(why)
        return self.Values(**{p.name: p.typed(raw[p.name]) for p in self.params})

    def defaults(self, **given):
        """The typed object of the defaults (`given` for those known only at start)."""
        return self.values({**{p.name: p.default for p in self.params}, **given})

    def updated(self, values, changes):
        """`values` with accepted changes applied: a mapping or rclpy Parameters (name, value)."""
        new = {n: self.by_name[n].typed(v) for n, v in _pairs(changes) if n in self.by_name}
        return dataclasses.replace(values, **new) if new else values

    # ------------------------------------------------------------------ on a node
    def declare(self, node, names=None, defaults=None):
        """Declare the parameters (those in `names`, default all) with their descriptors; `defaults` replaces
        the table's default where a node knows it only at start. A value given at start outside its choices,
        range or type is a ParamError naming it."""
        from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
        defaults = defaults or {}
        for p in self.params:
            if names is not None and p.name not in names:
                continue
            try:
                got = node.declare_parameter(p.name, defaults.get(p.name, p.default), p.descriptor()).value
            except (InvalidParameterTypeException, InvalidParameterValueException) as e:
                raise ParamError('%s: parameter %s: %s' % (self.node, p.name, e)) from None
            why = p.problem(got)
            if why:
                raise ParamError('%s: %s' % (self.node, why))

    def bind(self, node, check=None):
        """Refuse changes outside the choices (rclpy itself refuses wrong types, ranges and read-only ones)
        with their reason, then ask `check` (the node's own rules, e.g. 'read at configure') about the rest."""
        def on_set(params):
            from rcl_interfaces.msg import SetParametersResult
            why = self.refusal(params)
            if why:
                return SetParametersResult(successful=False, reason=why)
            return check(params) if check is not None else SetParametersResult(successful=True)
        node.add_on_set_parameters_callback(on_set)

    def read(self, node, undeclared=None):
        """Every value of the table, in one typed object: the declared ones from the node, those not declared
        yet from `undeclared` (a node that must read some parameters to know another's default)."""
        undeclared = undeclared or {}
        return self.values({n: undeclared[n] if n in undeclared else node.get_parameter(n).value
                            for n in self.names})


def _pairs(changes):
    if isinstance(changes, Mapping):
        return list(changes.items())
    out = []
    for c in changes:
        out.append((c.name, c.value) if hasattr(c, 'name') else tuple(c))
    return out
