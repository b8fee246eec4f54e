"""Parameter metadata for frozen dataclasses, shared by validation and ROS parameter declaration.

A parameter set is a frozen dataclass whose fields carry ``spec(...)`` metadata. The same
metadata validates the dataclass (``validate_fields``) and becomes the ROS parameter
descriptor (description, unit, range) in the nodes, so there is one source of truth.
"""
import dataclasses
import math
import typing
from typing import Any


def spec(description: str, unit: str = "", low: float | None = None, high: float | None = None,
         choices: tuple[str, ...] | None = None, read_only: bool = False) -> dict[str, Any]:
    """Metadata for one dataclass field (``field(default=..., metadata=spec(...))``)."""
    return {"description": description, "unit": unit, "low": low, "high": high,
            "choices": choices, "read_only": read_only}


def field_spec(f: dataclasses.Field) -> dict[str, Any]:
    return f.metadata if "description" in f.metadata else spec(f.name)


def validate_fields(obj: Any) -> None:
    """Check every field of ``obj`` against its spec; raise ValueError naming the field."""
    for f in dataclasses.fields(obj):
        s = field_spec(f)
        value = getattr(obj, f.name)
        values = value if isinstance(value, (tuple, list)) else (value,)
        for v in values:
            if isinstance(v, bool) or v is None:
                continue
            if isinstance(v, str):
                if s["choices"] and v not in s["choices"]:
                    raise ValueError(f"{f.name}: {v!r} is not one of {', '.join(s['choices'])}")
                continue
            if not isinstance(v, (int, float)):
                continue
            if not math.isfinite(v):
                raise ValueError(f"{f.name}: must be finite, got {v}")
            if s["low"] is not None and v < s["low"]:
                raise ValueError(
                    f"{f.name}: {v} is below the minimum {s['low']} {s['unit']}".rstrip())
            if s["high"] is not None and v > s["high"]:
                raise ValueError(
                    f"{f.name}: {v} is above the maximum {s['high']} {s['unit']}".rstrip())



def build_dataclass(cls: type, values: dict) -> Any:
    """``cls`` from a mapping of its fields: nested dicts, dotted names, or attribute paths.

    Keys may be ``"drive.force_limit_n"``, ``("drive", "force_limit_n")`` or a nested
    ``{"drive": {"force_limit_n": ...}}``; an unknown key raises ValueError naming it, so a typo
    in a configuration file is an error, not a silently ignored setting.
    """
    paths: dict[tuple[str, ...], Any] = {}

    def collect(prefix: tuple[str, ...], mapping: dict) -> None:
        for key, value in mapping.items():
            path = prefix + (tuple(key.split(".")) if isinstance(key, str) else tuple(key))
            if isinstance(value, dict):
                collect(path, value)
            else:
                paths[path] = value

    collect((), values)
    return _build(cls, paths, "")


def _build(cls: type, paths: dict[tuple[str, ...], Any], where: str) -> Any:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for path in paths:
        if path[0] not in names:
            raise ValueError(f"{where}{'.'.join(path)}: unknown parameter")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            sub = {k[1:]: v for k, v in paths.items() if k[0] == f.name}
            kwargs[f.name] = _build(hints[f.name], sub, f"{where}{f.name}.")
        elif (f.name,) in paths:
            value = paths[(f.name,)]
            if hints[f.name] is float and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            elif typing.get_origin(hints[f.name]) is tuple:
                value = tuple(value)
            kwargs[f.name] = value
        elif any(k[0] == f.name for k in paths):
            raise ValueError(f"{where}{f.name}: is not a group of parameters")
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ValueError(f"{where.rstrip('.') or cls.__name__}: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{where}{exc}") from None


def flat_parameters(obj: Any, prefix: str = "") -> dict[str, Any]:
    """``{dotted name: value}`` of a dataclass, as a ``ros__parameters`` YAML wants it."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out.update(flat_parameters(value, f"{prefix}{f.name}."))
        else:
            out[f"{prefix}{f.name}"] = list(value) if isinstance(value, tuple) else value
    return out
