"""Every controller behind one interface, and the episode loop that scores them.

An :class:`Agent` is reset with the env and the profile of the coming episode (offline
planners such as the DP use it to plan; causal agents ignore it) and then asked for a level
per observation. :func:`make_agent` builds any of ``AGENT_NAMES``; learned agents (``bc``,
``ppo``, ``ppo_scratch``) load from a models directory written by ``regen train``.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from dp_expert.baselines import (
    FixedBeta,
    IdealBeta,
    best_fixed_beta,
    greedy_plan,
    predictive_plan,
)
from dp_expert.dp import DPSolver
from dp_expert.rollout import Decider, decider_plan
from regen_env import kernel as K
from regen_env.env import RegenBrakingEnv
from regen_env.model import VehicleModel
from regen_env.profiles import Profile

PLANNERS = ("dp", "greedy", "best_fixed_beta", "predictive")
"""Agents that plan the episode at reset. ``predictive`` is causal all the same: its plan is
the closed-loop run of a controller that uses only the pedal up to now (``predictive_plan``)."""
CONTROLLERS = ("fixed_beta", "fixed_beta_free", "ideal_beta", "max_front")
LEARNED = ("bc", "ppo", "ppo_scratch")
GUARDED = ("bc_guarded", "ppo_guarded", "max_front_guarded", "bc_rollout_guarded",
           "ppo_rollout_guarded")
"""An agent behind the baseline guard (:mod:`agents.guard`), which keeps it at or above
fixed beta on the guard's pedal scenarios; any rate limit. ``*_rollout_guarded``: the
rollout arbiter's decisions, guarded."""
ROLLOUT = ("bc_rollout", "ppo_rollout")
"""A learned agent behind the rollout arbiter (:mod:`agents.arbiter`): at every interval the
level whose simulated future, continued by the policy, max_front or fixed beta on causal
pedal scenarios, is best; any rate limit."""
REFINED = ("bc_refined", "ppo_refined")
"""A learned agent behind the forecast refiner (:mod:`agents.refiner`): its level, unless both
forecasts of the coming interval's pedal (held, and extrapolated at its rate) say it stores
over 0.2 % less than their best; then the level nearest it among those within 0.2 % of the
best in either (in a hold judged on the hold's tremor forecasts instead, and after a
tremor's reversal, with the floors of :mod:`agents.refiner`). Without a rate limit only."""
AGENT_NAMES = PLANNERS + CONTROLLERS + LEARNED + GUARDED + ROLLOUT + REFINED
"""Every agent name ``regen evaluate`` accepts."""


class Agent(Protocol):
    """A braking controller."""

    name: str
    rate_limited: bool
    """False for an agent meant to run without the rate limit (``fixed_beta_free``)."""

    def reset(self, env: RegenBrakingEnv, profile: Profile) -> None:
        """Prepare for an episode of ``profile`` in ``env``."""

    def act(self, obs: np.ndarray, env: RegenBrakingEnv) -> int:
        """Commanded level for the current observation."""


@dataclass
class PlanAgent:
    """Replays a plan made at reset by an offline planner (it sees the whole profile)."""

    name: str
    planner: Callable[[VehicleModel, Profile], np.ndarray]
    rate_limited: bool = True
    _plan: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    _k: int = 0

    def reset(self, env: RegenBrakingEnv, profile: Profile) -> None:
        """Plan the episode."""
        self._plan, self._k = self.planner(env.model, profile), 0

    def act(self, obs: np.ndarray, env: RegenBrakingEnv) -> int:
        """The plan's next level."""
        level = int(self._plan[self._k])
        self._k += 1
        return level


@dataclass
class ControllerAgent:
    """A causal rule built from the model: observation -> level."""

    name: str
    factory: Callable[[VehicleModel], Callable[[np.ndarray], int]]
    rate_limited: bool = True
    _ctl: Callable[[np.ndarray], int] | None = None

    def reset(self, env: RegenBrakingEnv, profile: Profile) -> None:
        """Build the rule for this env's model."""
        self._ctl = self.factory(env.model)

    def act(self, obs: np.ndarray, env: RegenBrakingEnv) -> int:
        """The rule's level."""
        assert self._ctl is not None, "reset() first"
        return self._ctl(obs)


@dataclass
class PolicyAgent:
    """A learned policy, greedy (deterministic) under the env's rate-limit mask."""

    name: str
    policy: Any
    coding: Any
    """The policy's ActionCoding (its action -> the env's level)."""
    rate_limited: bool = True
    meta: dict[str, Any] | None = None
    """The checkpoint's metadata (env keyword arguments, training report)."""

    def reset(self, env: RegenBrakingEnv, profile: Profile) -> None:
        """Nothing to prepare: the policy is causal."""

    def act(self, obs: np.ndarray, env: RegenBrakingEnv) -> int:
        """The policy's most likely feasible level (its controller on this one row)."""
        from agents.network import policy_controller  # torch only where a policy acts

        return int(policy_controller(self.policy, self.coding)(obs[None])[0])


@dataclass
class GuardedAgent:
    """A causal agent behind a safeguard: the baseline guard, the rollout arbiter or the refiner.

    At reset the safeguard runs the inner agent in closed loop on the episode's car, reading
    the pedal only up to each decision (:func:`agents.guard.guarded_decisions`,
    :func:`agents.arbiter.arbitrated_plan`), and the episode then replays the levels it
    applied. The guard can run an arbiter (``bc_rollout_guarded``): it guards the arbiter's
    decisions.
    """

    name: str
    inner: Agent
    safeguard: str = "guard"
    """``"guard"`` (any inner agent), ``"rollout"`` or ``"refine"`` (a learned inner agent)."""
    rate_limited: bool = True
    """It runs in the evaluation's env."""
    _plan: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    _k: int = 0

    @property
    def meta(self) -> dict[str, Any] | None:
        """The inner agent's checkpoint metadata (None for a rule)."""
        return getattr(self.inner, "meta", None)

    def reset(self, env: RegenBrakingEnv, profile: Profile) -> None:
        """Run the inner agent behind the safeguard."""
        if self.safeguard in ("rollout", "refine"):
            self._plan = decider_plan(env.model, profile, self.decider(env, profile))
        else:
            from agents.guard import guarded_decisions

            self._plan = guarded_decisions(env.model, profile,
                                           _decider(self.inner, env, profile),
                                           what=self.inner.name)
        self._k = 0

    def decider(self, env: RegenBrakingEnv, profile: Profile) -> Decider:
        """The arbiter's (or refiner's) decisions over the inner learned policy."""
        from agents.arbiter import arbiter_decider
        from agents.network import policy_controller
        from agents.refiner import refined_decider

        inner: Any = self.inner
        inner.reset(env, profile)
        control = policy_controller(inner.policy, inner.coding)
        if self.safeguard == "refine":
            return refined_decider(env.model, profile, control)
        return arbiter_decider(env.model, profile, control)

    def act(self, obs: np.ndarray, env: RegenBrakingEnv) -> int:
        """The guarded run's next level."""
        level = int(self._plan[self._k])
        self._k += 1
        return level


def _decider(agent: Agent, env: RegenBrakingEnv, profile: Profile) -> Decider:
    """``agent``'s decisions for the guard: an arbiter's own, or ``act`` on the observation."""
    if isinstance(agent, GuardedAgent) and agent.safeguard == "rollout":
        return agent.decider(env, profile)
    agent.reset(env, profile)
    return lambda car: agent.act(car.obs[0], env)


def _best_beta_plan(model: VehicleModel, profile: Profile) -> np.ndarray:
    return best_fixed_beta(model, profile)[1]


@dataclass
class BestFixedBetaAgent(PlanAgent):
    """The best fixed beta in hindsight (a sweep); ``extra`` reports the beta it chose."""

    planner: Callable[[VehicleModel, Profile], np.ndarray] = _best_beta_plan
    extra: dict[str, Any] = field(default_factory=dict)

    def reset(self, env: RegenBrakingEnv, profile: Profile) -> None:
        """Sweep beta on this profile and keep the best plan (and the beta, for results)."""
        beta, self._plan = best_fixed_beta(env.model, profile)
        self._k, self.extra = 0, {"beta": beta}


def _max_front(model: VehicleModel) -> Callable[[np.ndarray], int]:
    """Always the top level: under a rate limit, ramp up as fast as it allows.

    A reference for learned agents: with D = 3 the DP mostly ramps, and this trivial causal
    rule gets within about 0.3 % of it on average (docs/agents.md).
    """
    top = model.n_levels - 1
    return lambda obs: top


def _dp(model: VehicleModel, profile: Profile) -> np.ndarray:
    return DPSolver(model).solve(profile).plan


@dataclass
class DPAgent(PlanAgent):
    """The DP's plan; ``extra`` reports whether the DP is the optimum on this profile.

    ``dp_converged`` is the solver's fixed point (see :class:`dp_expert.dp.DPResult`);
    ``dp_dominated`` says a rival plan stored more, so the plan is the best one found, not
    a proven optimum (a car sliding in a curve, docs: "The DP").
    """

    planner: Callable[[VehicleModel, Profile], np.ndarray] = _dp
    extra: dict[str, Any] = field(default_factory=dict)

    def reset(self, env: RegenBrakingEnv, profile: Profile) -> None:
        """Solve the DP on this profile."""
        result = DPSolver(env.model).solve(profile)
        self._plan, self._k = result.plan, 0
        self.extra = {"dp_converged": result.converged, "dp_dominated": result.dominated}


def make_agent(name: str, models_dir: str | os.PathLike | None = None) -> Agent:
    """Build an agent by name (learned ones from ``models_dir``).

    Raises:
        ValueError: for an unknown name, or a learned agent without a usable checkpoint.
    """
    if name == "dp":
        return DPAgent(name)
    if name == "greedy":
        return PlanAgent(name, greedy_plan)
    if name == "predictive":
        return PlanAgent(name, predictive_plan)
    if name == "best_fixed_beta":
        return BestFixedBetaAgent(name)
    if name in ("fixed_beta", "fixed_beta_free"):
        return ControllerAgent(name, FixedBeta, rate_limited=name == "fixed_beta")
    if name == "ideal_beta":
        return ControllerAgent(name, IdealBeta)
    if name == "max_front":
        return ControllerAgent(name, _max_front)
    if name in GUARDED:
        return GuardedAgent(name, make_agent(name.removesuffix("_guarded"), models_dir))
    if name in ROLLOUT:
        return GuardedAgent(name, make_agent(name.removesuffix("_rollout"), models_dir),
                            safeguard="rollout")
    if name in REFINED:
        return GuardedAgent(name, make_agent(name.removesuffix("_refined"), models_dir),
                            safeguard="refine")
    if name in LEARNED:
        if models_dir is None:
            raise ValueError(f"agent {name!r}: needs --models DIR (written by regen train)")
        from agents.policy import checkpoint_env, coding_for, load_policy, policy_config

        path = Path(models_dir) / name
        policy, meta = load_policy(path)
        return PolicyAgent(name, policy, coding_for(checkpoint_env(meta, f"policy {path}"),
                                                    policy_config(meta)), meta=meta)
    raise ValueError(f"agent {name!r}: unknown; known: {', '.join(AGENT_NAMES)}")


def run_episode(env: RegenBrakingEnv, profile: Profile, agent: Agent,
                substeps: bool = False) -> tuple[dict[str, Any], dict[str, Any]]:
    """One episode; return the results.json entry and per-step traces.

    With ``substeps`` the traces also hold ``substeps``: per physics substep, its start
    time, the ECE R13-H band at the braking intensity applied there and the front share
    beta of the torque applied (the band and beta of the same substep).
    """
    agent.reset(env, profile)
    env.record_substeps(substeps)
    obs, _ = env.reset(options={"profile": profile})
    tr: dict[str, Any] = {k: [] for k in (
        "time_s", "speed_mps", "pedal_mm", "demand_nm", "front_em_nm", "front_friction_nm",
        "rear_em_nm", "rear_friction_nm", "battery_kj_cum", "beta", "demand_met", "level")}
    tr["v0_mps"], tr["pedal0_mm"] = [float(obs[K.OBS_V])], [float(obs[K.OBS_PEDAL])]
    info: dict[str, Any] = {}
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(agent.act(obs, env))
        done = terminated or truncated
        for key, val in (("time_s", info["time_s"]), ("speed_mps", info["speed_mps"]),
                         ("pedal_mm", obs[K.OBS_PEDAL]), ("demand_nm", info["demand_nm"]),
                         ("front_em_nm", info["front_em_nm"]),
                         ("front_friction_nm", info["front_friction_nm"]),
                         ("rear_em_nm", info["rear_em_nm"]),
                         ("rear_friction_nm", info["rear_friction_nm"]),
                         ("battery_kj_cum", info["ledger_battery_kj"]),
                         ("beta", info["beta"]), ("demand_met", info["demand_met"]),
                         ("level", info["applied_level"])):
            tr[key].append(float(val))
    if substeps:
        rows = env.substep_trace()
        tr["substeps"] = {"t_s": (rows[:, K.T_TIME] - 0.5 * rows[:, K.T_DT]).tolist(),
                          "dt_s": rows[:, K.T_DT].tolist(),
                          "beta_min": rows[:, K.T_BETA_LO].tolist(),
                          "beta_max": rows[:, K.T_BETA_HI].tolist(),
                          "beta": rows[:, K.T_BETA].tolist()}
        env.record_substeps(False)
    ledger = env.ledger()
    entry = {"battery_kj": ledger["battery_kj"], "friction_kj": ledger["friction_kj"],
             "ledger": ledger, "levels": [int(v) for v in tr["level"]]}
    return entry | getattr(agent, "extra", {}), tr
