"""RL Zoo hyperparameters shipped with the package (``python -m rl_zoo3.train --conf-file``).

``PPO`` is the path of ``hyperparams.yml``: PPO on random profiles with the rewards scaled
by 0.01 (``reward_scale``), 8 envs, 2e5 steps. The tests run it for a few thousand steps.
RL Zoo's evaluation env takes ``--eval-env-kwargs`` only (docs/integrations.md).
"""

from __future__ import annotations

from pathlib import Path

PPO = str(Path(__file__).with_name("hyperparams.yml"))
"""The PPO hyperparameter file."""
