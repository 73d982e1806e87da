"""Typed configs from JSON-like dicts, checked where the values enter.

The configs are frozen dataclasses; :func:`from_dict` builds one from a dict (a ``--set``
override, a checkpoint's ``meta.json``) and checks every value against its field's annotation,
as tyro does for the command line: nested dataclasses recurse, tuples are built from lists, a
bool is not an int, a float must be finite, ``X | None`` admits null. :func:`check_range` is
the one-line way for a ``__post_init__`` to bound its numbers. Every error is a one-line
``ValueError`` that names the field. :func:`parse_value` and :func:`parse_settings` read the
``NAME=VALUE`` text of the command line (``--set``, ``pdejepa tune --try``, the benchmarks' ``--compare``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing


def parse_value(raw: str):
    """A command-line value: JSON where it parses (true, 3, 0.25, 1e-3), else the text itself (newton)."""
    try:
        return json.loads(raw)
    except json.JSONDecodeError:
        return raw


def parse_settings(text: str, names, flag: str) -> dict:
    """``NAME=VALUE,...`` (e.g. "refine=newton,refine_steps=2") as a dict, each value by
    :func:`parse_value`; refused for an item that is not NAME=VALUE with NAME one of ``names``."""
    out = {}
    for item in filter(None, (i.strip() for i in text.split(","))):
        key, sep, raw = (x.strip() for x in item.partition("="))
        if not sep or key not in names:
            raise ValueError(f"{flag} {text!r}: {item!r} is not NAME=VALUE with NAME one of {', '.join(names)}")
        out[key] = parse_value(raw)
    return out


def from_dict(cls, d, where: str = ""):
    """An instance of the dataclass ``cls`` from ``d``; missing fields take their defaults.
    ``where`` is the dotted path of ``d`` inside an outer config (for the error messages)."""
    name = where.rstrip(".") or cls.__name__
    if not isinstance(d, dict):
        raise ValueError(f"{name} must be an object with {cls.__name__} fields, got {d!r}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(d) - set(fields))
    if unknown:
        raise ValueError(f"unknown config key {where}{unknown[0]} (the {cls.__name__} fields are "
                         f"{', '.join(fields)})")
    missing = [n for n, f in fields.items() if n not in d
               and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ValueError(f"{name} lacks the field {missing[0]}")
    hints = typing.get_type_hints(cls)
    values = {k: _typed(hints[k], v, where + k) for k, v in d.items()}
    try:
        return cls(**values)
    except ValueError as e:  # the dataclass's own checks (ranges, divisibility)
        raise ValueError(f"{where.rstrip('.')}: {e}" if where else str(e)) from None


def _typed(tp, v, name: str):
    """``v`` as a value of the annotation ``tp``, or a ValueError naming ``name``."""
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, v, name + ".")
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType) and len(args) == 2 and type(None) in args:
        return None if v is None else _typed(next(a for a in args if a is not type(None)), v, name)
    if origin is dict:
        if not isinstance(v, dict):
            raise ValueError(f"{name} must be an object, got {v!r}")
        return {_typed(args[0], k, f"{name} key"): _typed(args[1], x, f"{name}[{k!r}]") for k, x in v.items()}
    if origin is tuple:
        if not isinstance(v, (list, tuple)):
            raise ValueError(f"{name} must be a list, got {v!r}")
        item_types = [args[0]] * len(v) if len(args) == 2 and args[1] is Ellipsis else list(args)
        if len(item_types) != len(v):
            raise ValueError(f"{name} must have {len(item_types)} entries, got {len(v)}")
        return tuple(_typed(t, x, f"{name}[{i}]") for i, (t, x) in enumerate(zip(item_types, v)))
    if tp is bool and isinstance(v, bool):
        return v
    if tp is int and isinstance(v, int) and not isinstance(v, bool):
        return v
    if tp is float and isinstance(v, (int, float)) and not isinstance(v, bool):
        if not math.isfinite(v):
            raise ValueError(f"{name} must be a finite number, got {v!r}")
        return float(v)
    if tp is str and isinstance(v, str):
        return v
    if tp not in (bool, int, float, str):
        raise TypeError(f"{name}: annotation {tp!r} is not supported by typed_config")
    kind = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}[tp]
    raise ValueError(f"{name} must be {kind}, got {v!r}")


def check_range(cfg, names: str, *, at_least: float | None = None, above: float | None = None,
                at_most: float | None = None) -> None:
    """Raise a ValueError for the first of the space-separated fields ``names`` of ``cfg``
    outside the bounds."""
    for name in names.split():
        v = getattr(cfg, name)
        if at_least is not None and not v >= at_least:
            raise ValueError(f"{name} must be >= {at_least}, got {v!r}")
        if above is not None and not v > above:
            raise ValueError(f"{name} must be > {above}, got {v!r}")
        if at_most is not None and not v <= at_most:
            raise ValueError(f"{name} must be <= {at_most}, got {v!r}")
