"""Gymnasium's vector info layout: one array per key, a boolean ``_key`` mask beside it.

Gymnasium 1.x vector envs (``SyncVectorEnv``, ``AsyncVectorEnv``) batch the sub-envs'
info dicts key by key (``VectorEnv._add_info``): ``infos[key]`` holds one entry per sub-env
and ``infos["_" + key]`` says which sub-envs have that key this step; nested dicts are
batched the same way, recursively. Entries of sub-envs without the key are zeros (``None``
for strings). The native vector env builds that layout directly from its batch arrays, so
its infos equal ``SyncVectorEnv``'s over the single env (``tests/test_vector_env.py``).
"""

from __future__ import annotations

from typing import Any

import numpy as np


def masked(values: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """``values`` (arrays with one entry per sub-env, or nested dicts of them) with masks.

    Entries where ``mask`` is False are zeroed (``None`` in object arrays), as Gymnasium
    leaves the sub-envs that did not report a key; the arrays are the caller's own (a
    zeroed one is a copy).
    """
    out: dict[str, Any] = {}
    every = bool(mask.all())
    # each key's own mask: a row of one block (one allocation, not one per key)
    masks = np.repeat(mask[None, :], len(values), axis=0)
    for (key, value), key_mask in zip(values.items(), masks, strict=True):
        if isinstance(value, dict):
            out[key] = masked(value, mask)
        elif every:
            out[key] = value
        else:
            arr = np.array(value, copy=True)
            arr[~mask] = None if arr.dtype == object else 0
            out[key] = arr
        out[f"_{key}"] = key_mask
    return out


def merge(first: dict[str, Any], second: dict[str, Any]) -> dict[str, Any]:
    """Two masked info dicts in one; where both have a key, ``second``'s sub-envs win."""
    out = dict(first)
    for key, value in second.items():
        if key.startswith("_"):
            continue  # a mask: merged with its key
        mask = second[f"_{key}"]
        if key not in out:
            out[key], out[f"_{key}"] = value, mask
            continue
        if isinstance(value, dict):
            out[key] = merge(out[key], value)
        else:
            combined = np.array(out[key], copy=True)
            combined[mask] = value[mask]
            out[key] = combined
        out[f"_{key}"] = out[f"_{key}"] | mask
    return out
