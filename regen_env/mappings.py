"""JSON settings: frozen dataclasses built from mappings; a run's recorded settings compared."""

from __future__ import annotations

import dataclasses
import json
import numbers
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def dataclass_kwargs(cls: type, data: object, where: str, what: str = "field") -> dict[str, Any]:
    """``data`` as keyword arguments of dataclass ``cls``; JSON lists become tuples.

    Raises:
        ValueError: naming ``where``, for a non-mapping or an unknown key (the known ones are
            listed); the dataclass validates the values itself.
    """
    known = [f.name for f in dataclasses.fields(cls)]
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: expected a mapping of {', '.join(known)}, got {data!r}")
    unknown = sorted(str(k) for k in data if k not in known)
    if unknown:
        raise ValueError(f"{where}: unknown {what}(s) {unknown}; known: {', '.join(known)}")
    return {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}


def typed_value(cls: type, name: str, value: Any, where: str) -> Any:
    """``value`` checked against the annotation of field ``name`` of dataclass ``cls``.

    Understands the annotations of our config classes: ``int`` (not bool), ``float`` (any
    real number, returned as float), ``bool``, ``str``, ``X | None``, ``tuple[X, ...]``
    (a JSON/YAML list becomes a tuple) and ``Any``; others (nested configs) pass through
    for their own class to check.

    Raises:
        ValueError: naming ``where.name``, the expected type and the value.
    """
    hint = typing.get_type_hints(cls)[name]
    ok, out = _conform(hint, value)
    if not ok:
        raise ValueError(f"{where}.{name}: expected {_describe(hint)}, got {value!r}")
    return out


def _conform(hint: Any, value: Any) -> tuple[bool, Any]:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any:
        return True, value
    if origin in (types.UnionType, typing.Union):
        for option in args:
            ok, out = _conform(option, value)
            if ok:
                return True, out
        return False, value
    if hint is type(None):
        return value is None, value
    if hint is bool:
        return isinstance(value, bool), value
    if hint is int:
        return isinstance(value, numbers.Integral) and not isinstance(value, bool), value
    if hint is float:
        real = isinstance(value, numbers.Real) and not isinstance(value, bool)
        return real, float(value) if real else value
    if hint is str:
        return isinstance(value, str), value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            return False, value
        item = args[0] if args else Any
        items = [_conform(item, v) for v in value]
        return all(ok for ok, _ in items), tuple(v for _, v in items)
    return True, value  # a nested config or another class: checked by its own constructor


def _describe(hint: Any) -> str:
    if typing.get_origin(hint) in (types.UnionType, typing.Union):
        return " or ".join(_describe(a) for a in typing.get_args(hint))
    if hint is type(None):
        return "null"
    if typing.get_origin(hint) is tuple:
        return f"a list, each entry {_describe(typing.get_args(hint)[0])}"
    names = {int: "an integer", float: "a number", bool: "true or false", str: "a string"}
    return names.get(hint, getattr(hint, "__name__", str(hint)))


def json_differences(old: Any, new: Any, ignore: tuple[str, ...] = (), prefix: str = ""
                     ) -> list[str]:
    """Where two JSON values differ, as ``dotted.key: old vs new``.

    Keys in ``ignore`` (dotted from the top) are skipped.
    """
    if isinstance(old, dict) and isinstance(new, dict):
        return [d for k in sorted(set(old) | set(new)) if f"{prefix}{k}" not in ignore
                for d in json_differences(old.get(k), new.get(k), ignore, f"{prefix}{k}.")]
    return [] if old == new else [f"{prefix.rstrip('.')}: {old!r} vs {new!r}"]


def refuse_other_settings(path: Path, settings: Any, whose: str, advice: str,
                          ignore: tuple[str, ...] = ()) -> None:
    """Refuse to resume the run whose settings ``path`` recorded if ``settings`` differ.

    ``settings``: JSON values (compared after a JSON round trip, so tuples equal lists);
    ``whose`` names them in the message ("this config's"), ``advice`` says what to do
    instead; keys in ``ignore`` (dotted) change no result. A run that recorded nothing yet
    (no file) may resume with any.

    Raises:
        ValueError: naming the file and every setting that differs, theirs first; naming
            the file where it cannot be read as JSON.
    """
    if not path.exists():
        return
    try:
        recorded = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:  # a directory, not UTF-8, not JSON (edited by hand)
        raise ValueError(f"{path}: the run's recorded settings cannot be read ({exc}); "
                         f"{advice}, or use another --out") from exc
    differ = json_differences(recorded, json.loads(json.dumps(settings)), ignore=ignore)
    if differ:
        raise ValueError(f"{path}: the run was made with other settings ({', '.join(differ)}: "
                         f"theirs vs {whose}); {advice}, or use another --out")
