"""ROS parameters from spec'd frozen dataclasses: one parameter per field, one source of truth.

A node declares a parameter set with ``declare(node, ParamsClass, prefix)``; nested dataclass
fields become dotted names (``design_model.mass_kg``). Descriptors carry the field's description,
unit and range, so rclpy itself rejects out-of-range values; the dataclass's own validation
(cross-field checks) runs in ``ParameterSet.validate_change`` for changes at run time.

Every node of the graph is a ``ParameterNode``: an integer is accepted wherever a double is
declared (``-p pk1v:=2000``, ``pk1v: 2000`` in a parameter file, ``ros2 param set ... 2000``),
as the same double; rclpy alone refuses it for its type. A value refused at declaration (at
start-up) raises ValueError starting with the parameter's name, as a refused live set does.
"""
import dataclasses
import re
import sys
import typing
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from platform_sim.parameter_spec import build_dataclass, field_spec

_BIG = sys.float_info.max


def _descriptor(f: dataclasses.Field, type_: type, read_only: bool) -> ParameterDescriptor:
    s = field_spec(f)
    text = s["description"] + (f" [{s['unit']}]" if s["unit"] else "")
    if s["choices"]:
        text += f" (one of: {', '.join(s['choices'])})"
    d = ParameterDescriptor(description=text, read_only=read_only or bool(s["read_only"]))
    if s["low"] is not None or s["high"] is not None:
        if type_ is float:
            d.floating_point_range = [FloatingPointRange(
                from_value=float(s["low"] if s["low"] is not None else -_BIG),
                to_value=float(s["high"] if s["high"] is not None else _BIG), step=0.0)]
        elif type_ is int:
            d.integer_range = [IntegerRange(
                from_value=int(s["low"] if s["low"] is not None else -(2**62)),
                to_value=int(s["high"] if s["high"] is not None else 2**62), step=1)]
    return d


_AS_DOUBLES = {Parameter.Type.INTEGER: Parameter.Type.DOUBLE,
               Parameter.Type.INTEGER_ARRAY: Parameter.Type.DOUBLE_ARRAY}


def as_declared_double(parameter: Parameter, declared: Parameter.Type) -> Parameter:
    """``parameter`` as a double (or double array) if it is an integer one for a parameter
    declared ``declared`` so; otherwise unchanged. Only integers a double holds exactly are
    converted (beyond 2**53 the refusal for its type stands)."""
    if _AS_DOUBLES.get(parameter.type_) != declared:
        return parameter
    value = parameter.value
    converted = float(value) if declared == Parameter.Type.DOUBLE else [float(v) for v in value]
    exact = (converted == value if declared == Parameter.Type.DOUBLE
             else all(c == v for c, v in zip(converted, value, strict=True)))
    return Parameter(parameter.name, declared, converted) if exact else parameter


def _declared_type(entry: tuple) -> Parameter.Type | None:
    """The type a ``declare_parameters`` entry declares, if it gives one."""
    if len(entry) < 2 or entry[1] is None:
        return None
    if isinstance(entry[1], Parameter.Type):
        return entry[1]
    try:
        return Parameter.Type.from_parameter_value(entry[1])
    except TypeError:
        return None


class ParameterNode(Node):
    """A node whose double parameters take integers too (see the module's docstring), and
    whose declarations, refused, name the parameter first."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.add_pre_set_parameters_callback(self._integers_as_doubles)

    def _integers_as_doubles(self, params: list[Parameter]) -> list[Parameter]:
        """Live sets (``ros2 param set``, the parameter services): before rclpy's type check."""
        return [as_declared_double(p, Parameter.Type(self.describe_parameter(p.name).type))
                if self.has_parameter(p.name) else p for p in params]

    def declare_parameters(self, namespace: str, parameters: list, ignore_override=False):
        """rclpy's, with an integer override of a double parameter (a command line's, a
        parameter file's) taken as that double, and a refusal as one line naming it."""
        for entry in parameters:
            name = f"{namespace}.{entry[0]}" if namespace else entry[0]
            declared = _declared_type(entry)
            override = self._parameter_overrides.get(name)  # rclpy 7.1 has no public accessor
            if override is not None and declared is not None and not ignore_override:
                self._parameter_overrides[name] = as_declared_double(override, declared)
        try:
            return super().declare_parameters(namespace, parameters, ignore_override)
        except InvalidParameterTypeException as exc:
            name, value, expected = _refused(str(exc))
            raise ValueError(f"{name}: {value} is of the wrong type; expected {expected}"
                             ) from None
        except InvalidParameterValueException as exc:
            text = str(exc)
            name = text.rsplit(": ", 1)[-1]
            reason = text.split("Reason: ", 1)[-1].rsplit(f": {name}", 1)[0]
            raise ValueError(f"{name}: {reason}") from None


def named(reason: str, names: list[str]) -> str:
    """``reason`` led by the parameters it is about (``pk2v: PDF linear closed loop is
    unstable ...``), unless it already starts with one of them."""
    if not names or any(reason.startswith(n) or reason.startswith(n.rsplit(".", 1)[-1])
                        for n in names):
        return reason
    return f"{', '.join(names)}: {reason}"


def _refused(text: str) -> tuple[str, str, str]:
    """(name, value and its type, expected type) of InvalidParameterTypeException's text."""
    found = re.match(r"Trying to set parameter '(.*)' to '(.*)' of type '(\w+)', expecting "
                     r"type '(?:Type\.)?(\w+)'", text, re.S)
    if found is None:
        return text.rsplit(": ", 1)[-1], "the value", "another type"
    name, value, got, expected = found.groups()
    return name, f"{value!r} ({got.lower()})", expected.lower()


def _leaf_fields(cls: type, prefix: str):
    """(dotted name, field, python type, path of attribute names) for every leaf of ``cls``."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        type_ = hints[f.name]
        name = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(type_):
            for sub in _leaf_fields(type_, name + "."):
                yield sub[0], sub[1], sub[2], (f.name, *sub[3])
        else:
            yield name, f, type_, (f.name,)


class ParameterSet:
    """A dataclass's fields declared as ROS parameters on ``node`` under ``prefix``."""

    def __init__(self, node: Node, cls: type, prefix: str = "", default: Any | None = None,
                 read_only: bool = False):
        """``read_only``: every parameter of the set, whatever its own spec says."""
        self.cls = cls
        self.prefix = prefix
        default = default if default is not None else cls()
        self._leaves = list(_leaf_fields(cls, prefix))
        self._defaults: dict[str, Any] = {}
        for name, f, type_, path in self._leaves:
            value = default
            for attr in path:
                value = getattr(value, attr)
            self._defaults[name] = list(value) if isinstance(value, tuple) else value
            if isinstance(value, tuple):
                if not value:  # declared by type alone it would stay unset: lost by a dump
                    raise ValueError(f"{name}: an empty array cannot be a ROS parameter's value")
                value = list(value)
            node.declare_parameter(name, value, _descriptor(f, type_, read_only))
        self._node = node
        self.value = self._from(self._current())

    def changed(self) -> list[str]:
        """The parameters (dotted names) given values other than their defaults: at start-up,
        those a refusal of the whole set is about."""
        return [name for name, value in self._current().items()
                if value != self._defaults[name]]

    def _current(self) -> dict[str, Any]:
        return {name: self._node.get_parameter(name).value for name, *_ in self._leaves}

    def _from(self, by_name: dict[str, Any]) -> Any:
        """Build the dataclass from parameter values by dotted name (raises ValueError)."""
        values = {path: by_name[name] for name, _, _, path in self._leaves if name in by_name}
        try:
            return build_dataclass(self.cls, values)
        except ValueError as exc:
            raise ValueError(f"{self.prefix}{exc}") from None

    def validate_change(self, params: list[Parameter]) -> tuple[SetParametersResult, Any]:
        """The result to return from an on-set callback, and the new value if it succeeds."""
        mine = {p.name: p.value for p in params if p.name.startswith(self.prefix)
                and any(p.name == n for n, *_ in self._leaves)}
        if not mine:
            return SetParametersResult(successful=True), None
        current = self._current()
        current.update(mine)
        try:
            value = self._from(current)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc)), None
        return SetParametersResult(successful=True), value
