"""The env's info: one flat dict of numbers, the same keys at reset and at every step.

Libraries that batch infos (Gymnasium's vector envs, Minari's ``DataCollector``, TorchRL)
need the same keys at reset and at every step, and numbers they can stack. The single env
and the native vector env both build their infos here, from the kernel's output rows
(:func:`info_dict`); a reset, or a vector env's autoreset, reports an empty interval
(:func:`empty_interval`). The nested ledger (``env.ledger()``, the SB3 wrapper's episode
infos) is built here too (:func:`ledger_dict`).
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from typing import Any

import numpy as np

from regen_env import kernel as K

INFO_COLUMNS = (("beta", K.O_BETA), ("front_em_nm", K.O_TEM_F),
                ("front_friction_nm", K.O_TFR_F), ("rear_em_nm", K.O_TEM_R),
                ("rear_friction_nm", K.O_TFR_R), ("demand_nm", K.O_TTOT),
                ("applied_nm", K.O_APPLIED), ("cut_frac", K.O_CUT),
                ("demand_met", K.O_DEMAND_MET), ("abs_active_frac", K.O_ABS),
                ("speed_mps", K.O_SPEED))
"""Info keys read from the kernel's output row, and their columns."""

LEDGER_INFO_KEYS = tuple(f"ledger_{k}" for k in (*K.LEDGER_KEYS, *K.LEDGER_DETAIL_KEYS))
"""The cumulative ledger in the info, flat: ``ledger_`` + the ledger's keys and its
detail's (:func:`ledger_dict`)."""

INFO_KEYS = ("applied_level", "battery_kj", "time_s", *(k for k, _ in INFO_COLUMNS),
             *LEDGER_INFO_KEYS)
"""Every info key, at reset and at every step (all numbers)."""


_STEP_KEYS = (*(k for k, _ in INFO_COLUMNS), *LEDGER_INFO_KEYS)
_STEP_COLUMNS = operator.itemgetter(*(c for _, c in INFO_COLUMNS),
                                    *range(K.O_LEDGER, K.O_LEDGER + K.N_LEDGER))


def info_dict(columns: Sequence[Any] | np.ndarray, applied_level: Any,
              time_s: Any) -> dict[str, Any]:
    """The info, in :data:`INFO_KEYS`' order.

    ``columns[c]`` is the kernel's output column ``c``: a float for one car (an output row
    as a list), an array for a batch (the transposed output rows).
    """
    info = {"applied_level": applied_level, "battery_kj": columns[K.O_BATT] * 1e-3,
            "time_s": time_s}
    # one itemgetter call for the rest: this runs at every step of every env
    info.update(zip(_STEP_KEYS, _STEP_COLUMNS(columns), strict=True))
    return info


def empty_interval(state: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Kernel output rows of an empty interval at these states, what a reset reports.

    Zero torques and energy, ``demand_met`` 1, the planar speed
    (``components.planar_speed``) and the ledger so far. Shape: (B, N_OUT).
    """
    out = np.empty((state.shape[0], K.N_OUT))
    K.empty_intervals(state, params, out)
    return out


def ledger_kj(state: np.ndarray, params: np.ndarray) -> dict:
    """The cumulative energy ledger in kJ (docs/contracts.md) of one car, from its state row."""
    dest = np.empty((1, K.N_LEDGER))
    K.ledgers(state[None], params[None], dest)
    return ledger_dict(dest[0])


def ledger_dict(values: np.ndarray) -> dict:
    """Ledger dict from kernel ledger values: floats for shape (N_LEDGER,), arrays for (B, ...).

    Top-level keys ``kernel.LEDGER_KEYS``; the finer breakdown, including
    ``closure_error_kj`` (energy given up minus the sinks), in the nested ``detail``.
    """
    n = len(K.LEDGER_KEYS)
    if values.ndim == 1:
        vals = values.tolist()
        ledger: dict = dict(zip(K.LEDGER_KEYS, vals[:n], strict=True))
        ledger["detail"] = dict(zip(K.LEDGER_DETAIL_KEYS, vals[n:], strict=True))
        return ledger
    cols = values.T.copy()
    ledger = dict(zip(K.LEDGER_KEYS, cols[:n], strict=True))
    ledger["detail"] = dict(zip(K.LEDGER_DETAIL_KEYS, cols[n:], strict=True))
    return ledger
