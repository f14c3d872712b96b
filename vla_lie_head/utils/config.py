"""Dataclass configs <-> dicts, YAML files and ``key.sub=value`` command-line overrides.

Strict on purpose: an unknown key is a typo that would otherwise silently run the default.
"""

from __future__ import annotations

import dataclasses
import json
import re
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


def to_dict(cfg: Any) -> Any:
    """Recursively turn dataclasses (and tuples) into plain JSON/YAML-able values."""
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return {f.name: to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, (list, tuple)):
        return [to_dict(v) for v in cfg]
    if isinstance(cfg, dict):
        return {k: to_dict(v) for k, v in cfg.items()}
    if isinstance(cfg, Path):
        return str(cfg)
    return cfg


def _unwrap_optional(tp: Any) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return tp


class ConfigTypeError(ValueError):
    """A config value of the wrong type; the message names the field, the value and the expected type."""


def _type_name(tp: Any) -> str:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is type(None):
        return "null"
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in args)
    if origin in (tuple, list):
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            return f"a list of {len(args)} ({', '.join(_type_name(a) for a in args)})"
        return f"a list of {_type_name(args[0]) if args else 'values'}"
    names = {bool: "true or false", int: "an integer", float: "a number", str: "a string", dict: "a mapping"}
    if tp in names:
        return names[tp]
    return getattr(tp, "__name__", str(tp))


class _Mismatch(Exception):
    pass


_SECTION = re.compile(r"[a-z_]\w*(\.[a-z_]\w*)*")  # `where` that is a config section (policy.backbone)


def _check(value: Any, tp: Any, field: str, where: str, root: str) -> Any:
    """``value`` as type ``tp`` (numbers widened to float, lists to tuples); ``_Mismatch`` if it is not one."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any or tp is object or isinstance(tp, typing.TypeVar):
        return value
    if tp is type(None):
        if value is None:
            return None
        raise _Mismatch
    if origin is typing.Literal:
        if value in args:
            return value
        raise _Mismatch
    if origin in (typing.Union, types.UnionType):
        for a in sorted(args, key=lambda a: a is not type(None)):  # null first, then in declared order
            try:
                return _check(value, a, field, where, root)
            except _Mismatch:
                continue
        raise _Mismatch
    if origin in (tuple, list) or tp in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise _Mismatch
        if origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis):
            if len(value) != len(args):
                raise _Mismatch
            items = [_check(v, a, f"{field}[{i}]", where, root) for i, (v, a) in enumerate(zip(value, args))]
        else:
            items = [_check(v, args[0], f"{field}[{i}]", where, root) for i, v in enumerate(value)] if args else list(value)
        return tuple(items) if (origin or tp) is tuple else items
    if origin is dict or tp is dict:
        if isinstance(value, dict):
            return value
        raise _Mismatch
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if isinstance(value, dict):
            return from_dict(tp, value, f"{where}.{field.rsplit('.', 1)[-1]}", _field=field, _root=root)
        raise _Mismatch
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise _Mismatch
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise _Mismatch
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):  # YAML 1.1 reads 1e-4 (no dot) as a string
            try:
                return float(value)
            except ValueError:
                raise _Mismatch from None
        raise _Mismatch
    if tp is str or tp is Path:
        if isinstance(value, (str, Path)):
            return tp(value)
        raise _Mismatch
    if isinstance(tp, type) and not isinstance(value, tp):
        raise _Mismatch
    return value


def check_field(value: Any, tp: Any, field: str, where: str = "", root: str = "") -> Any:
    """Check (and normalise) one config value; the error names the field, the value and the expected type."""
    try:
        return _check(value, tp, field, where, root or where)
    except _Mismatch:
        hint = " (quote it to pass a string)" if _unwrap_optional(tp) is str and not isinstance(value, str) else ""
        root = root or where
        origin = f" [{root}]" if root and not _SECTION.fullmatch(root) else ""
        raise ConfigTypeError(
            f"config field {field}: expected {_type_name(tp)}, got {value!r} ({type(value).__name__}){hint}{origin}"
        ) from None


def from_dict(cls: type[T], data: dict[str, Any] | None, where: str = "", _field: str = "",
              _root: str = "") -> T:
    """Build dataclass ``cls`` from ``data``; unknown keys and wrongly typed values raise naming the field.

    ``where`` says where the values came from (a file, ``policy``); nested fields are named by their
    dotted path (``optim.lr``). Every value is checked against the field's annotation (bool, int,
    float, str, tuples/lists of them, Optional, Literal, nested dataclasses), so that a typo such as
    ``optim.max_steps=2.5`` or ``data.augment=maybe`` is refused instead of silently misbehaving.
    """
    if data is not None and not isinstance(data, dict):
        raise ConfigTypeError(f"config field {_field or where or cls.__name__}: expected a mapping, "
                              f"got {data!r} ({type(data).__name__})")
    data = dict(data or {})
    where = where or cls.__name__
    root = _root or where
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise KeyError(f"{where}: unknown field(s) {unknown}; valid fields are {sorted(names)}")
    prefix = _field or (where if _SECTION.fullmatch(where) else "")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        kwargs[f.name] = check_field(data[f.name], hints[f.name], f"{prefix}.{f.name}" if prefix else f.name,
                                    where, root)
    return cls(**kwargs)


def load_yaml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"config file not found: {path}")
    with path.open() as fh:
        data = yaml.safe_load(fh) or {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a config file must hold a mapping at the top, got {type(data).__name__}")
    return data


_KEY = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*")  # a dotted field path: optim.lr, heads.lie.sigma_max


def parse_override(item: str) -> tuple[list[str], Any, str]:
    """``key.sub=value`` -> (the key's parts, the value parsed as YAML, the value's text).

    The grammar shared by every command: the key is a dotted field path; the value is YAML
    (``3``, ``1e-4``, ``true``, ``null``, ``[0, 1]``, ``{path: zero}``, ``'123'`` for a string).
    """
    if "=" not in item:
        raise ValueError(f"override {item!r}: expected the form key.sub=value")
    key, raw = (part.strip() for part in item.split("=", 1))
    if not _KEY.fullmatch(key):
        raise ValueError(f"override {item!r}: {key!r} is not a dotted field name (e.g. optim.lr)")
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError as err:
        reason = str(err).splitlines()[0]
        raise ValueError(f"override {item!r}: the value is not valid YAML ({reason})") from None
    return key.split("."), value, raw


def field_type(cls: Any, parts: list[str], sections: dict[str, type] | None = None) -> Any:
    """The annotation of the field at ``parts`` inside dataclass ``cls`` (``None`` where it is not known).

    ``sections`` types fields that ``cls`` annotates loosely (``{"policy": PolicyConfig}``).
    """
    tp: Any = cls
    for i, name in enumerate(parts):
        dotted = ".".join(parts[: i + 1])
        if sections and dotted in sections:
            tp = sections[dotted]
            continue
        tp = _unwrap_optional(tp)
        if not (dataclasses.is_dataclass(tp) and isinstance(tp, type)):
            return None
        hints = typing.get_type_hints(tp)
        if name not in hints:
            return None
        tp = hints[name]
    return tp


def _as_declared(value: Any, raw: str, tp: Any) -> Any:
    """A string field keeps an unquoted number or boolean as the text typed (``run_name=2024``, ``shard=0/4``)."""
    scalar = (bool, int, float)
    base = _unwrap_optional(tp)
    if base in (str, Path) and isinstance(value, scalar):
        return raw
    origin, args = typing.get_origin(base), typing.get_args(base)
    if origin in (list, tuple) and args and _unwrap_optional(args[0]) in (str, Path) and isinstance(value, list):
        if origin is list or (len(args) == 2 and args[1] is Ellipsis):
            return [str(v).lower() if isinstance(v, bool) else str(v) if isinstance(v, scalar) else v for v in value]
    return value


def apply_overrides(data: dict[str, Any], overrides: list[str], cls: Any = None,
                    sections: dict[str, type] | None = None) -> dict[str, Any]:
    """Apply ``a.b.c=value`` overrides (see :func:`parse_override`) to a nested dict, in place.

    With ``cls`` (the dataclass ``data`` will build) a value is read as its field declares where YAML
    alone would guess wrong (a string field given ``2024``); the type check itself is ``from_dict``'s,
    so every error names the field, the value and the expected type.
    """
    for item in overrides:
        parts, value, raw = parse_override(item)
        if cls is not None:
            value = _as_declared(value, raw, field_type(cls, parts, sections))
        node = data
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ValueError(f"override {item!r}: {p!r} is not a section")
        node[parts[-1]] = value
    return data


_BARE = re.compile(r"[\w./@+~-]+")  # flag text that YAML reads as the user means it (numbers, names, paths)


def _flag_text(token: str) -> str:
    return token if _BARE.fullmatch(token) else json.dumps(token)  # a JSON string is a YAML string


def flag_override(field: str, raw: str | list[str] | None) -> list[str]:
    """A command-line shorthand (``--seeds 0 1``) as the override it stands for (``seeds=[0, 1]``).

    Shorthand flags carry text, never their own types: the text goes through the same grammar as
    ``--set`` (text with spaces, commas or colons-and-spaces is quoted so that it stays one string).
    """
    if raw is None:
        return []
    if isinstance(raw, list):
        return [f"{field}=[{', '.join(_flag_text(t) for t in raw)}]"]
    return [f"{field}={_flag_text(raw)}"]
