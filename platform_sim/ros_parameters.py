"""ROS parameters from spec'd frozen dataclasses: one parameter per field, one source of truth.

A node declares a parameter set with ``declare(node, ParamsClass, prefix)``; nested dataclass
fields become dotted names (``design_model.mass_kg``). Descriptors carry the field's description,
unit and range, so rclpy itself rejects out-of-range values; the dataclass's own validation
(cross-field checks) runs in ``ParameterSet.validate_change`` for changes at run time.
"""
import dataclasses
import sys
import typing
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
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
        for name, f, type_, path in self._leaves:
            value = default
            for attr in path:
                value = getattr(value, attr)
            if isinstance(value, tuple):
                if not value:  # declared by type alone it would stay unset: lost by a dump
                    raise ValueError(f"{name}: an empty array cannot be a ROS parameter's value")
                value = list(value)
            node.declare_parameter(name, value, _descriptor(f, type_, read_only))
        self._node = node
        self.value = self._from(self._current())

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
