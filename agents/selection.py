"""Ranking candidate policies by their *worst family*, not by their mean.

``regen train`` chooses among BC variants (seeds, codings, temperatures) and among PPO
checkpoints on a held-out split. A mean in kJ lets a candidate buy a rare family's loss
with a common family's gain, and a policy that holds up off its training distribution is
one whose worst kind of pedal is good. So a :class:`SelectionSplit` scores a policy per
family (as % of the DP on each profile, averaged over the family's profiles, families as
:func:`regen_env.profiles.profile_family` names them) and ranks by the worst family's
mean, then by the mean over all profiles (:meth:`SelectionScore.key`).

The DP's energy on each split profile is solved once, when the split is built.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.base import Agent, make_agent, run_episode
from agents.network import ActionCoding, greedy_rollout
from regen_env.config import EnvConfig
from regen_env.env import RegenBrakingEnv
from regen_env.profiles import Profile, profile_family, random_profiles


@dataclass(frozen=True)
class SelectionScore:
    """One policy's score on a :class:`SelectionSplit`."""

    family_pct: dict[str, float]
    """Mean % of the DP per family."""
    mean_pct: float
    """Mean % of the DP over all the split's profiles."""
    mean_kj: float
    """Mean battery energy over all the split's profiles [kJ]."""

    @property
    def worst_family(self) -> str:
        """The family with the lowest mean % of the DP."""
        return min(self.family_pct, key=self.family_pct.__getitem__)

    @property
    def worst_family_pct(self) -> float:
        """That family's mean % of the DP."""
        return self.family_pct[self.worst_family]

    def key(self) -> tuple[float, float]:
        """Sort key, larger is better: the worst family first, the overall mean on ties."""
        return self.worst_family_pct, self.mean_pct

    def beats(self, other: SelectionScore, min_gain: float = 0.0) -> bool:
        """True if this ranks above ``other`` by more than ``min_gain``.

        The worst family must be more than ``min_gain`` (a fraction) above ``other``'s, or
        equal to it with a higher overall mean.
        """
        mine, theirs = self.worst_family_pct, other.worst_family_pct
        return mine > theirs * (1.0 + min_gain) or (mine == theirs
                                                    and self.mean_pct > other.mean_pct)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SelectionScore:
        """The inverse of :meth:`to_dict`."""
        return cls(dict(data["family_pct"]), float(data["mean_pct"]), float(data["mean_kj"]))

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (in ``report.json``)."""
        return {"worst_family": self.worst_family, "worst_family_pct": self.worst_family_pct,
                "mean_pct": self.mean_pct, "mean_kj": self.mean_kj,
                "family_pct": dict(sorted(self.family_pct.items()))}


@dataclass(frozen=True)
class SelectionSplit:
    """Held-out profiles with their families and the DP's energy on each."""

    env: RegenBrakingEnv
    """The env the candidates are run in (its car and rate limit)."""
    profiles: tuple[Profile, ...]
    """The split's profiles."""
    families: tuple[str, ...]
    """Each profile's family."""
    dp_kj: np.ndarray
    """The DP's battery energy on each profile [kJ]. Shape: (len(profiles),)."""

    def __post_init__(self) -> None:
        """Validate; raise ValueError naming what is wrong."""
        if not self.profiles:
            raise ValueError("selection split: needs at least one profile")
        if len(self.families) != len(self.profiles) or self.dp_kj.shape != (
                len(self.profiles),):
            raise ValueError(f"selection split: {len(self.profiles)} profiles, "
                             f"{len(self.families)} families, dp_kj {self.dp_kj.shape}")
        if not np.all(self.dp_kj > 0.0):
            bad = self.profiles[int(np.argmin(self.dp_kj))].name
            raise ValueError(f"selection split: the DP recovers nothing on {bad!r}; "
                             "a % of the DP means nothing there")

    @classmethod
    def build(cls, env: RegenBrakingEnv, profiles: list[Profile]) -> SelectionSplit:
        """Solve the DP on every profile (once) and tag the families."""
        dp = make_agent("dp")
        dp_kj = np.array([run_episode(env, p, dp)[0]["battery_kj"] for p in profiles])
        return cls(env, tuple(profiles), tuple(profile_family(p) for p in profiles), dp_kj)

    @classmethod
    def draw(cls, env: EnvConfig, n: int, seed: int) -> SelectionSplit:
        """A split of ``n`` profiles from ``env``'s generator with ``seed``, run in ``env``."""
        return cls.build(RegenBrakingEnv(**env.to_dict()), random_profiles(n, seed,
                                                                            env.generator))

    def head(self, n: int) -> SelectionSplit:
        """The split of the first ``n`` profiles (no new DP solve)."""
        return SelectionSplit(self.env, self.profiles[:n], self.families[:n], self.dp_kj[:n])

    def score_agent(self, agent: Agent) -> SelectionScore:
        """Run ``agent`` on every profile; its per-family and overall score."""
        return self._score(np.array([run_episode(self.env, p, agent)[0]["battery_kj"]
                                     for p in self.profiles]))

    def _score(self, kj: np.ndarray) -> SelectionScore:
        """The score of battery energies on the split's profiles [kJ]."""
        pct = 100.0 * kj / self.dp_kj
        fams = np.array(self.families)
        return SelectionScore({str(f): float(pct[fams == f].mean()) for f in sorted(set(fams))},
                              float(pct.mean()), float(kj.mean()))

    def score(self, policy: Any, coding: ActionCoding) -> SelectionScore:
        """The deterministic policy's score (its greedy action on every observation).

        All profiles at once (:func:`agents.network.greedy_rollout`): what
        :meth:`score_agent` gives a ``PolicyAgent``, 20-40 times faster.
        """
        return self._score(greedy_rollout(policy, coding, self.env.model, self.profiles))
