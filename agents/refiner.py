"""The forecast refiner: a learned policy's level, moved to one the pedal's forecast rates best.

Without a rate limit a level binds only the coming interval, so the best causal choice is
the level that stores most over that interval on the pedal the driver will apply. The
``predictive`` baseline takes the best level on a forecast of that pedal (extrapolated at
its present rate, :func:`dp_expert.baselines.rate_forecast`); a policy cloned from the DP
takes what the DP did in similar observations. Each fails where the other holds:

- on a held pedal the forecast is right and the physics exact under any conditions, while
  the policy, off its training conditions (a steep descent, ice), is off by 25-40 levels
  for whole holds (docs/generalisation.md, fifth round);
- where the pedal is about to change (a tap, a step, a press from rest) the forecast is
  wrong and the policy's learned anticipation is what pays.

The refiner keeps the policy's level unless both forecasts of the coming interval's pedal,
held (:func:`~dp_expert.baselines.hold_forecast`) and extrapolated at its rate
(:func:`~dp_expert.baselines.rate_forecast`), say it stores more than :data:`TOLERANCE`
less than their best level; then it applies the level nearest the policy's among those
within that tolerance in either forecast. On a held pedal the two agree and are right; on a
changing or noisy one they disagree, and the policy's anticipation decides. A forecast in
which no level stores more than :data:`agents.arbiter.TIE_J` (the pedal at rest; the
arbiter's scenarios use the same rule) accepts every level. Once the pedal has been held
for :data:`agents.holds.HOLD_S` (:class:`~agents.holds.HoldDetector`), the hold's *tremor
forecasts* alone judge (:func:`tremor_energy`: the pedal moving over the interval from its
present stroke to each stroke observed in the hold, their mean energy), and they accept
only levels that also store at least fixed beta's level in their mean: on a long hold they
are right (the rate forecast extrapolates tremor), and a 0.2 % tolerance per interval is
more than fixed beta's whole gap to the DP on a light hold (docs/generalisation.md, fifth
and seventh rounds). On a pedal held still they are the held forecast, and their best
level is taken (:data:`STILL_MM`, nineteenth round); with tremor, the
held pedal alone rated levels that lost a few tenths of a percent an interval once the foot
moved (sixteenth round). Outside a hold, after a *reversal* (:func:`reversal_peak`: the
stroke rose over the interval before last and fell by more than :data:`REVERSAL_MM` over
the last one, as a trembling foot does) the level is raised, where it is lower, to the
lowest level within the tolerance on the pedal held at the stroke before the dip: a level
too low for the pedal the driver comes back to has cost up to a quarter of an interval's
energy, one too high 2-4 % (docs/generalisation.md, thirteenth round). The first interval
of a release that follows an upward tremor step counts as a reversal too; there the raised
level costs the 2-4 %. Once the driver has pumped the pedal this episode (eased to a trough
above rest and pressed out of it: :attr:`agents.holds.EpisodeMemory.pumped`), every fall of
the stroke by more than :data:`REVERSAL_MM`, and the interval after it, is treated so, with
the episode's deepest stroke for the one before the dip (:func:`pump_peak`): the next press
comes back that deep (seventeenth round). On a road whose μ is below one observed earlier
in the episode (an ice patch: :class:`~agents.holds.EpisodeMemory`), where every level
brakes alike, the level is chosen among those also within the tolerance on the pedal held
with that earlier grip, wherever any is: when the patch ends within the interval, a level
fit for the ice cost up to a fifth of the interval's energy (docs/generalisation.md,
fourteenth round). Once the stroke has fallen by more than :data:`REVERSAL_MM` in one
interval within the last :data:`MOVE_WINDOW_S` (:func:`unsteady`: a foot that does not
hold still, as in pumping or a noisy trace, or one that has just released), outside a
hold the choice is restricted to the levels whose mean energy over the *move forecasts*
(:func:`move_energy`: the pedal moving from its present stroke by each change of the
stroke between consecutive observations over that window) is within
:data:`MOVE_TOLERANCE` of the best level's: the forecasts' accepted levels among them, or
where there are none, all of them. When a press went on out of a dip, the level the held
and rate forecasts rated best had sent up to a fifth of the interval's energy to the front
friction brake (docs/generalisation.md, nineteenth round).

*Guaranteed*: it reads the pedal only up to the present (the forecasts are built from the
observation; tested). Outside a hold, the level the forecasts choose stores at least
``1 - TOLERANCE`` of the best level's energy on at least one forecast pedal and, while the
foot is unsteady, at least ``1 - MOVE_TOLERANCE`` of the best on the mean of the move
forecasts (where no level meets both, the second alone); a forecast in which no level
stores more than :data:`~agents.arbiter.TIE_J` accepts every level. After a reversal, or
once pumped on a fall and the interval after it, the level may then only be raised, to
the lowest level within ``TOLERANCE`` on the pedal held at the stroke before the dip, or
at the episode's deepest. In a hold, within ``TOLERANCE`` on the mean of the tremor
forecasts (on a pedal held still, :data:`STILL_MM`, their best level), and at least fixed
beta's level's there.
*Measured only*: everything against real profiles. Under a rate limit the one-interval
forecast cannot see what a ramp buys later, so the refiner would undo the ramps the DP
makes; use the rollout arbiter
(:mod:`agents.arbiter`) there, which is why :func:`refined_decider` refuses a rate limit.
"""

from __future__ import annotations

import numpy as np

from agents.arbiter import TIE_J, BatchController, policy_level
from agents.holds import EpisodeMemory, HoldDetector
from dp_expert.baselines import (
    FixedBeta,
    held_at,
    hold_forecast,
    interval_energies,
    ramp_energies,
    rate_forecast,
)
from dp_expert.rollout import Decider
from regen_env import kernel as K
from regen_env.model import VehicleModel
from regen_env.profiles import MAX_STROKE_MM, Profile
from regen_env.state import Batch

TOLERANCE = 0.002
"""Share of a forecast's best energy the policy's level may give up [-]: the largest of
0.1, 0.2 and 0.3 % with which the default no-limit BC has no profile below fixed beta on
two validation sets of the training families (96 profiles of seed 2000 with the
generator's conditions, and the same draws with mu 0.1-1, grade +-0.08 rad and
payload to 500 kg), where it costs BC 0.02 point of the mean or none. Not tuned on the
held-out families, but the second forecast was added after the held-out ``noisy`` family
had shown the rate forecast alone following the noise (docs/generalisation.md, fifth
round)."""

STILL_MM = 0.1
"""Largest spread of a hold's strokes for the pedal to be held still [mm]: there the
tremor forecasts are the held pedal, and the refiner takes their best level, without the
tolerance. Within it, the level nearest the policy's was fixed beta's: on hand-built holds
at 14 mm (no tremor) 44, where 36 is best, 0.01 point below fixed beta on all 12 (nineteenth
round: 1 after this rule). No generated profile moved (their tremor spreads over 1-3 mm in
a hold); 9 of UDDS's 65 events did, by at most 0.01 kJ."""

MOVE_TOLERANCE = 0.0025
"""Share of the move forecasts' best mean energy a level may give up while the foot is
:func:`unsteady` [-] (:func:`move_energy`). On a rising press a level too low sends the
front axle's share to its friction brake, up to a fifth of the interval's energy, while one
too high gives up 1-2 %: the mean over the moves the driver has just made weighs the two.
With every move of the episode forecast (nineteenth round), 1 % lifted the ``pumping``
draws' worst profile least (96.07 -> 96.49 %) and 0.1 % gave up most on the trained
``easing`` (99.84 -> 99.70 %). With the window, 0.25 and 0.1 % read alike on the draws'
``pumping`` (worst 97.54 / 97.17 and 97.78 / 97.00 %): the looser one, which overrides
the policy less, is kept."""

MOVE_WINDOW_S = 2.0
"""How far back the move forecasts look [s]: the changes of the stroke over the last 2 s
(4 intervals of 0.5 s). With every change of the episode, an easing press kept forecasting
the press it eased from (the trained ``easing``, 0.1 point of its mean)."""

MOVE_STEP_MM = 0.25
"""Resolution of the move forecasts [mm]: changes rounded to it are one forecast."""

REVERSAL_MM = 2.0
"""A fall of the stroke over the last interval, right after a rise, larger than this [mm] is
a reversal (:func:`reversal_peak`): above the default tremor (0.6 mm std), so on the
training families' validation sets the rule moves the mean by under 0.01 point. On a
steady pedal a release from a hold is none (the stroke did not rise into it), nor is an
easing press (it fell in the interval before as well); with tremor, either can be."""


def refined_decider(model: VehicleModel, profile: Profile, policy: BatchController,
                    tolerance: float = TOLERANCE) -> Decider:
    """The refiner's decision for the car of ``profile`` (module doc).

    Args:
        model: the vehicle model, without a rate limit.
        profile: the pedal the car drives (read only up to the present, through the car's
            observation).
        policy: the policy being refined.
        tolerance: :data:`TOLERANCE`, in [0, 1).

    Raises:
        ValueError: for a model with a rate limit or a tolerance outside [0, 1); the
            decider raises for a policy level outside the model's levels.
    """
    if model.max_level_step is not None:
        raise ValueError(f"the forecast refiner needs a model without a rate limit, got "
                         f"max_level_step={model.max_level_step}; under a rate limit use "
                         f"the rollout arbiter (agents bc_rollout, ppo_rollout)")
    if not (isinstance(tolerance, float | int) and 0.0 <= tolerance < 1.0):
        raise ValueError(f"tolerance: must be a number in [0, 1), got {tolerance!r}")

    fixed = FixedBeta(model)
    in_hold = HoldDetector(model.preset.sim.control_interval_s)
    n_moves = max(round(MOVE_WINDOW_S / model.preset.sim.control_interval_s), 1)
    seen = EpisodeMemory()

    def decide(car: Batch) -> int:
        wanted = policy_level(model, profile, policy, car)
        seen(car.obs[0])
        prefer = None
        if seen.earlier_grip is not None:  # on a patch of less grip: ready for it to end
            _, on_grip = interval_energies(model, profile, car, hold_forecast,
                                           seen.earlier_grip)
            prefer = _accepted(on_grip[None], tolerance)[0]
        held_now = in_hold(float(car.obs[0, K.OBS_T]), float(car.obs[0, K.OBS_PEDAL]))
        window = in_hold.window_mm
        if held_now:
            # in a hold: the tremor forecasts alone, floored at fixed beta
            levels, tremor = tremor_energy(model, profile, car, window)
            energy = tremor[None]
            floor = energy[:, np.searchsorted(levels, fixed.levels(car.obs[:1])[0])]
            still = np.ptp(window) <= STILL_MM  # the held pedal is the forecast: its best
            return refine(levels, energy, wanted, 0.0 if still else tolerance, floor, prefer)
        levels, held = interval_energies(model, profile, car, hold_forecast)
        _, rate = interval_energies(model, profile, car, rate_forecast)
        level = refine(levels, np.stack([held, rate]), wanted, tolerance, prefer=prefer,
                       guard=move_guard(model, profile, car,
                                        seen.recent_moves_mm(n_moves)))
        peak = pump_peak(window, seen)
        if peak is None:
            peak = reversal_peak(window)
        if peak is None:
            return level
        _, back = interval_energies(model, profile, car, held_at(peak))
        return max(level, int(levels[_accepted(back[None], tolerance)[0]].min()))

    return decide


def refine(levels: np.ndarray, energy: np.ndarray, wanted: int,
           tolerance: float = TOLERANCE, floor_j: np.ndarray | None = None,
           prefer: np.ndarray | None = None, guard: np.ndarray | None = None) -> int:
    """The level nearest ``wanted`` among those within ``tolerance`` in some forecast.

    With a ``guard``, among those the guard also accepts, or where there are none, among
    the guard's.

    Args:
        levels: candidate levels, sorted. Shape: (L,).
        energy: each one's energy [J] on each forecast pedal. Shape: (F, L).
        wanted: the policy's level.
        tolerance: share of a forecast's best energy that may be given up.
        floor_j: the energy a level must also store in each forecast to be accepted by it
            [J] (fixed beta's level's). Shape: (F,); None = no floor.
        prefer: levels to choose among first, where any of them is accepted (those within
            the tolerance if the grip comes back). Shape: (L,) bool; None = no preference.
        guard: levels the move forecasts accept (:func:`move_guard`); applied before
            ``prefer``. Shape: (L,) bool; None = no guard.
    """
    within = _accepted(energy, tolerance)
    if floor_j is not None:
        within &= (energy >= np.asarray(floor_j)[:, None]) | _at_rest(energy)
    accepted = within.any(axis=0)
    if guard is not None:
        accepted = accepted & guard if (accepted & guard).any() else guard
    if prefer is not None and (accepted & prefer).any():
        accepted &= prefer
    near = levels[accepted]
    return int(near[np.argmin(np.abs(near - wanted))])


def tremor_energy(model: VehicleModel, profile: Profile, car: Batch,
                  window_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Car 0's rate-feasible levels and their mean energy over the hold's tremor forecasts.

    One forecast per stroke observed in the hold's window (the present one included, so
    the held pedal is one of them): the pedal moving from its present stroke to that one
    over the interval (:func:`~dp_expert.baselines.ramp_to`), each stroke weighted by how
    often it was observed, i.e. the plain mean over the window's entries. On a pedal held
    still every forecast is the held one. Shapes: (L,), (L,) [J].
    """
    return _mean_ramp_energy(model, profile, car, np.asarray(window_mm, np.float64))


def move_energy(model: VehicleModel, profile: Profile, car: Batch,
                moves_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Car 0's rate-feasible levels and their mean energy over the move forecasts.

    One forecast per change of the stroke between consecutive observations given (the
    refiner passes those of the last :data:`MOVE_WINDOW_S`,
    :meth:`agents.holds.EpisodeMemory.recent_moves_mm`): the pedal moving from its present
    stroke by that change over the interval (:func:`~dp_expert.baselines.ramp_to`, within
    [0, :data:`~regen_env.profiles.MAX_STROKE_MM`]), the changes rounded to
    :data:`MOVE_STEP_MM` and weighted by how often they were observed. The mean is the
    interval's energy if the driver moves the pedal as they just have. Shapes: (L,), (L,)
    [J].
    """
    moves = np.round(np.asarray(moves_mm, np.float64) / MOVE_STEP_MM) * MOVE_STEP_MM
    present = float(car.obs[0, K.OBS_PEDAL])
    return _mean_ramp_energy(model, profile, car,
                             np.clip(present + moves, 0.0, MAX_STROKE_MM))


def move_guard(model: VehicleModel, profile: Profile, car: Batch,
               moves_mm: np.ndarray) -> np.ndarray | None:
    """The levels within :data:`MOVE_TOLERANCE` on the move forecasts of ``moves_mm``.

    ``moves_mm``: the stroke's changes over the last :data:`MOVE_WINDOW_S`, oldest first.
    None (no guard) unless they are :func:`unsteady`. Shape: (L,) bool.
    """
    if not unsteady(moves_mm):
        return None
    _, moved = move_energy(model, profile, car, moves_mm)
    return _accepted(moved[None], MOVE_TOLERANCE)[0]


def unsteady(moves_mm: np.ndarray) -> bool:
    """Whether the stroke fell by more than :data:`REVERSAL_MM` in one of these intervals.

    Per control interval, as the reversal rule's threshold: 4 mm/s at the default 0.5 s.
    """
    return bool(np.any(np.asarray(moves_mm) < -REVERSAL_MM))


def _mean_ramp_energy(model: VehicleModel, profile: Profile, car: Batch,
                      targets_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Levels and mean energy [J] of the ramps to ``targets_mm``, each as often as given."""
    strokes, count = np.unique(targets_mm, return_counts=True)
    levels, energy = ramp_energies(model, profile, car, strokes)
    return levels, count @ energy / count.sum()


def reversal_peak(strokes_mm: np.ndarray) -> float | None:
    """The stroke before a reversal, if the last three observed strokes make one [mm].

    A reversal: the stroke rose from the third-last observation to the second-last and
    fell from it to the last by more than :data:`REVERSAL_MM` (oldest first; None where
    fewer than three are given or they make none). The refiner passes the hold detector's
    window, which holds three observations or more for a control interval under 1.5 s
    (:data:`agents.holds.HOLD_S` / 2); at longer intervals the rule never applies.
    """
    if len(strokes_mm) < 3:
        return None
    before, peak, now = (float(x) for x in strokes_mm[-3:])
    return peak if before < peak and peak - now > REVERSAL_MM else None


def pump_peak(strokes_mm: np.ndarray, seen: EpisodeMemory) -> float | None:
    """The episode's deepest stroke, where the driver pumps and the stroke has just fallen [mm].

    Where :attr:`~agents.holds.EpisodeMemory.pumped` and the stroke fell by more than
    :data:`REVERSAL_MM` over the last interval or the one before it (the last three of
    ``strokes_mm``, oldest first, the present one last), the stroke the refiner raises the
    level for, as after a reversal (and in place of the reversal's own): a pumping driver
    eases and comes back as deep (the ``pumping`` family: from 3-12 mm back to 20-40 mm
    within an interval or two). None otherwise.
    """
    falls = -np.diff(np.asarray(strokes_mm, np.float64)[-3:])
    return seen.peak_mm if seen.pumped and np.any(falls > REVERSAL_MM) else None


def _at_rest(energy: np.ndarray) -> np.ndarray:
    """Forecasts in which no level stores more than :data:`~agents.arbiter.TIE_J`. (F, 1)."""
    return energy.max(axis=1, keepdims=True) <= TIE_J


def _accepted(energy: np.ndarray, tolerance: float) -> np.ndarray:
    """Levels within ``tolerance`` of each forecast's best (every one at rest). (F, L)."""
    best = energy.max(axis=1, keepdims=True)
    return (energy >= best - tolerance * best) | _at_rest(energy)
