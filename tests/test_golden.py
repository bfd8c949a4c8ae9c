"""Results a refactoring must leave unchanged: recomputed and compared bit for bit.

The snapshot (``tests/golden/snapshot.json``, written by ``tests/golden_snapshot.py``) holds
the paper scenarios' energies and plans of every ``regen reproduce`` agent, a DP dataset's
arrays and a fixed-seed BC policy. A change meant to move them rewrites the file (and says
so in its commit); anything else that moves them is a regression.
"""

from __future__ import annotations

import json

from golden_snapshot import GOLDEN_PATH, snapshot


def test_results_are_unchanged_bit_for_bit() -> None:
    golden = json.loads(GOLDEN_PATH.read_text())
    now = json.loads(json.dumps(snapshot()))  # the same float round trip as the file
    for section in ("reproduction", "learning"):
        for key, value in golden[section].items():
            assert now[section][key] == value, f"{section}.{key} moved"
    assert now == golden
