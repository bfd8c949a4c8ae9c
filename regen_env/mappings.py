"""Building a frozen dataclass from a JSON mapping, refusing what it does not know."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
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
