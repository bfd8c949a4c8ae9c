"""Results a refactoring must leave unchanged: recomputed and compared bit for bit.

The snapshot (``tests/golden/snapshot.json``, written by ``tests/golden_snapshot.py``) holds
the paper scenarios' energies and plans of every ``regen reproduce`` agent, a DP dataset's
arrays and a fixed-seed BC policy. Everything is compared bit for bit but the policy's
probabilities, to ``LEARNING_RTOL`` (its float32 training follows the CPU's kernels). A
change meant to move them rewrites the file (and says so in its commit); anything else that
moves them is a regression.
"""

from __future__ import annotations

import json

import numpy as np
from golden_snapshot import GOLDEN_PATH, LEARNING_RTOL, snapshot

TOLERANT = ("bc_probs_projected", "bc_probs_first")
"""Learning entries compared to LEARNING_RTOL (float32 training follows the CPU's kernels)."""


def test_results_are_unchanged_bit_for_bit() -> None:
    golden = json.loads(GOLDEN_PATH.read_text())
    now = json.loads(json.dumps(snapshot()))  # the same float round trip as the file
    assert now.keys() == golden.keys()
    for section in ("reproduction", "learning"):
        assert now[section].keys() == golden[section].keys(), section
        for key, value in golden[section].items():
            if section == "learning" and key in TOLERANT:
                np.testing.assert_allclose(now[section][key], value, rtol=LEARNING_RTOL,
                                           atol=1e-7, err_msg=f"{section}.{key} moved")
            else:
                assert now[section][key] == value, f"{section}.{key} moved"
