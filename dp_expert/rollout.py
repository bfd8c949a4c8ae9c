"""Running plans and controllers in the env's kernel: the layer under the DP and baselines.

A *plan* is the applied level per control interval. Every planner (the DP, the baselines)
ends with one, and all of them are scored the same way: replayed here.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from regen_env import kernel as K
from regen_env.model import Batch, VehicleModel
from regen_env.profiles import Profile

Controller = Callable[[np.ndarray], int]
"""Maps one observation (the env's layout) to a commanded level."""

Decider = Callable[[Batch], int]
"""Maps the car (a batch of one: its state, applied level and observation) to a commanded
level. A :data:`Controller` reads the observation only; a safeguard that simulates ahead
(:func:`agents.arbiter.arbiter_decider`) reads the state as well."""


def n_stages(model: VehicleModel, profile: Profile) -> int:
    """Control intervals of a profile (the last one may be shorter)."""
    return int(math.ceil(profile.duration_s / model.preset.sim.control_interval_s - 1e-9))


def replay(model: VehicleModel, profile: Profile, plan: Sequence[int] | np.ndarray,
           initial_level: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Simulate a plan with the kernel (batch of one).

    Returns:
        (state rows at the start of each stage, shape (K, N_STATE); battery energy per
        stage [J], shape (K,)). Stages after the car stopped repeat its final state.
    """
    states, outputs, _ = replay_outputs(model, profile, plan, initial_level)
    return states, outputs[:, K.O_BATT].copy()


def replay_outputs(model: VehicleModel, profile: Profile, plan: Sequence[int] | np.ndarray,
                   initial_level: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`replay`, with every stage's whole output row and the level it applied.

    Returns:
        (state rows at the start of each stage, shape (K, N_STATE); output rows
        (``kernel.O_*`` columns), shape (K, N_OUT); applied levels (the plan's, where the
        rate limit allowed them), shape (K,)).
    """
    states, outputs, applied = replay_outputs_many(model, profile, np.asarray(plan)[None],
                                                   initial_level)
    return states[0], outputs[0], applied[0]


def replay_outputs_many(model: VehicleModel, profile: Profile, plans: np.ndarray,
                        initial_level: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`replay_outputs` of several plans on one profile, simulated together.

    Each car of a batch is simulated on its own, so every plan's rows are those it has
    replayed alone, bit for bit. Shapes: (P, K, N_STATE), (P, K, N_OUT), (P, K).

    Raises:
        ValueError: for plans that are not (P, L) integer levels of the model, L at most
            the profile's control intervals (:func:`check_plans`; a level out of range was
            clipped, a float truncated, a longer plan cut, until 2026-12-25).
    """
    plans = check_plans(model, profile, plans)
    n_plans = plans.shape[0]
    batch = model.new_batch(n_plans, profile.t_s.size)
    model.load_copies(batch, np.arange(n_plans), profile, initial_level)
    return model.step_plans(batch, plans)


def check_plans(model: VehicleModel, profile: Profile, plans: Any) -> np.ndarray:
    """``plans`` as an int64 array of shape (P, L), if each row is a plan for ``profile``.

    L is at most the profile's control intervals K: a shorter plan replays the first L
    (its energy is that of those stages alone).

    Raises:
        ValueError: naming the shape, the dtype or the first level out of range.
    """
    arr = np.asarray(plans)
    k = n_stages(model, profile)
    if arr.ndim != 2 or not 1 <= arr.shape[1] <= k:
        raise ValueError(f"plans: need shape (P, L), a level for each of the first L <= {k} "
                         f"control intervals of {profile.name!r}, got shape {arr.shape}")
    if arr.dtype.kind not in "iu":
        raise ValueError(f"plans: must be integer levels, got dtype {arr.dtype}")
    bad = np.argwhere((arr < 0) | (arr >= model.n_levels))
    if bad.size:
        i, k = (int(v) for v in bad[0])
        raise ValueError(f"plans: level {int(arr[i, k])} (plan {i}, stage {k}) outside "
                         f"[0, {model.n_levels - 1}]")
    return arr.astype(np.int64, copy=False)


def replay_many(model: VehicleModel, profile: Profile, plans: np.ndarray,
                initial_level: int = 0) -> np.ndarray:
    """Battery energy of several plans on one profile, simulated together [J]. Shape: (P,).

    Args:
        model: the env's model.
        profile: the profile every plan drives.
        plans: applied levels. Shape: (P, K).
        initial_level: the applied level at reset.
    """
    return plan_energies(replay_outputs_many(model, profile, plans, initial_level)[1])


def plan_energies(outputs: np.ndarray) -> np.ndarray:
    """Each plan's battery energy [J] from its output rows (P, K, N_OUT). Shape: (P,).

    Summed stage by stage in order, as an episode's rewards add up.
    """
    energy = np.zeros(outputs.shape[0])
    for k in range(outputs.shape[1]):
        energy += outputs[:, k, K.O_BATT]
    return energy


def controller_plan(model: VehicleModel, profile: Profile, controller: Controller,
                    initial_level: int = 0) -> np.ndarray:
    """Run a closed-loop controller in the kernel; return the applied levels. Shape: (K,).

    Raises:
        ValueError: for a controller built for another model (its ``model``: another level
            grid, rate limit or car, whose levels mean other torques), or a level the env
            would refuse.
    """
    own = getattr(controller, "model", None)
    if isinstance(own, VehicleModel) and own is not model and (
            (own.n_levels, own.max_level_step) != (model.n_levels, model.max_level_step)
            or not np.array_equal(own.base_row, model.base_row)):
        raise ValueError(f"controller: built for another model ({own.n_levels} levels, "
                         f"D = {own.max_level_step}) than the one it drives "
                         f"({model.n_levels} levels, D = {model.max_level_step}, or another "
                         f"car)")
    return decider_plan(model, profile, lambda car: controller(car.obs[0]), initial_level)


def decider_plan(model: VehicleModel, profile: Profile, decide: Decider,
                 initial_level: int = 0) -> np.ndarray:
    """:func:`controller_plan` for a :data:`Decider`. Shape: (K,)."""
    batch = model.new_batch(1, profile.t_s.size)
    model.load(batch, 0, profile, initial_level)
    model.observe(batch)
    plan = np.empty(n_stages(model, profile), dtype=np.int64)
    for k in range(plan.size):  # a level the env would refuse is refused here too
        batch.command[0] = model.check_level(
            decide(batch), f"controller at t = {float(batch.obs[0, K.OBS_T]):.2f} s of "
                           f"{profile.name!r}")
        model.step(batch)
        plan[k] = batch.applied[0]
    return plan
