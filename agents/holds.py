"""Holds of the pedal: detecting them, and planning through them with the DP on a held pedal.

A light pedal held for many seconds is where causal agents fall below fixed beta under a
rate limit (docs/generalisation.md, eleventh and twelfth rounds). Whether the rear motor
alone, a split near fixed beta's, or the front alone stores most turns on the stroke
to within a millimetre, and from a ramp the rate limit needs 10 or more intervals to reach
another of those. A look-ahead of a few seconds cannot see that; a plan over the next
:data:`HORIZON_S` of the hold can.

:class:`HoldDetector` says when the pedal is in a hold, from the strokes observed so far.
:class:`HoldPlanner` is used by the rollout arbiter (:mod:`agents.arbiter`) under a rate
limit. While the pedal is in a hold, the road's μ is not below one observed earlier this
episode (on an ice patch the arbiter's scenarios of the grip coming back decide), and the
car's speed is between :data:`MIN_SPEED_MPS` and the profiles' largest initial speed
(``regen_env.profiles.MAX_SPEED_MPS``; a car on a steep descent can pass it), it solves the
DP (:class:`dp_expert.dp.DPSolver`) from the applied level on two *held profiles*. Each
profile is built from the observation alone and holds for :data:`HORIZON_S`. One holds the
mean of the hold's observed strokes and one their largest: the tremor's peaks are what the
rear alone cannot carry. Each first level the rate limit allows is scored in each profile
by the DP's value, its stage reward plus the optimal value after it (eq. 27-29). The
planner keeps the arbiter's level where both profiles rate it best within a tie. Else it
moves to the nearest level that both rate best. Where they disagree on every level, it
moves to the nearest level of the best worst share, its value over each profile's best. A
move below the arbiter's level waits until the hold has lasted :data:`LOWER_AFTER_S` past
its detection.

*Guaranteed*: the planner reads the pedal only up to the present, the held profiles being
built from observed strokes, speed and μ and from the car's grade, load and present steer
angle; the arbiter's own level is kept outside holds. *Measured only*: everything against
real profiles. The held profiles start from the preset's initial state of charge, not the
car's, and the real pedal follows neither (docs/generalisation.md, twelfth round).
"""

from __future__ import annotations

import numpy as np

from dp_expert.dp import DPSolver
from regen_env import kernel as K
from regen_env.batched import present_value
from regen_env.levels import feasible_levels
from regen_env.model import VehicleModel
from regen_env.profiles import MAX_SPEED_MPS, Profile
from regen_env.state import Batch

HOLD_S = 3.0
"""How long the pedal must have stayed in a :data:`HOLD_BAND_MM` band, pressed, to be in a
hold [s]: longer than a training staircase's or press train's dwell (1-2.5 s, 1-3 s), so
a hold is not a step the policy learned to anticipate. Chosen for the refiner's fixed-beta
floor on its validation sets, where it costs no mean (docs/generalisation.md, seventh
round)."""
HOLD_BAND_MM = 4.0
"""Largest spread of the observed strokes over :data:`HOLD_S` that is still a hold [mm]:
the default tremor (0.6 mm std, clipped at 3 std) stays inside it, a staircase step
(5-12 mm) does not."""
HOLD_MIN_MM = 1.0
"""Smallest stroke of a hold [mm]: a pedal leaving rest is a press, not a hold."""

HORIZON_S = 20.0
"""How long the held profiles hold [s]: longer than most holds. With 10 and 40 s the
held-out families read the same to 0.01 point (docs/generalisation.md, twelfth round). A
held solve over it takes about 30 ms on the project's 2-core machine."""
PUMP_MM = 5.0
"""How far the pedal must rise out of an eased trough above rest, and how far below the
episode's deepest stroke so far that trough must be, for the driver to be pumping the pedal
[mm] (:attr:`EpisodeMemory.pumped`): above the default tremor (0.6 mm std, clipped at 3
std); the ``noisy`` family's (3 mm std) can reach it."""
LOWER_AFTER_S = 1.0
"""How long a hold must have lasted past its detection before the planner may lower the
arbiter's level [s] (raising it may start at once): under a rate limit a lower level costs
the ramp if the foot presses on, and a light foot that drifts deeper (``wander``) sat in
3 s holds it then left; 2 and 3 s read the same or worse (docs/generalisation.md,
eighteenth round)."""
MIN_SPEED_MPS = 1.0
"""Below this speed [m/s] the planner stands aside: a held profile must start above the
stop speed, and the car stops within about a second anyway."""


def starts_episode(t_s: float, last_t_s: float) -> bool:
    """Whether an observation at ``t_s`` [s] starts a new episode after one at ``last_t_s``.

    The one rule of every per-car memory here (:class:`HoldDetector`,
    :class:`EpisodeMemory`): time only runs forward within an episode, so an earlier time
    is a reset.
    """
    return t_s < last_t_s


class HoldDetector:
    """Whether the pedal is in a hold, from the strokes observed so far (one per interval).

    A hold: over the last :data:`HOLD_S` (its observations, the present one included) every
    stroke was at least :data:`HOLD_MIN_MM` and they spread over at most
    :data:`HOLD_BAND_MM`. It reads only strokes already observed; a second call at the same
    time replaces that time's stroke, an earlier time starts a new episode.
    """

    def __init__(self, interval_s: float) -> None:
        """Remember the strokes of the last HOLD_S at this control interval."""
        self._n = round(HOLD_S / interval_s) + 1
        self._t_s: list[float] = []
        self._strokes: list[float] = []

    def __call__(self, t_s: float, stroke_mm: float) -> bool:
        """Add the stroke [mm] observed at t_s [s]; True while the pedal is in a hold."""
        if self._t_s and t_s <= self._t_s[-1]:
            keep = 0 if starts_episode(t_s, self._t_s[-1]) else len(self._t_s) - 1
            self._t_s, self._strokes = self._t_s[:keep], self._strokes[:keep]
        self._t_s = [*self._t_s[1 - self._n:], t_s]
        self._strokes = [*self._strokes[1 - self._n:], stroke_mm]
        recent = self._strokes
        return (len(recent) == self._n and min(recent) >= HOLD_MIN_MM
                and max(recent) - min(recent) <= HOLD_BAND_MM)

    @property
    def window_mm(self) -> np.ndarray:
        """The strokes observed over the last :data:`HOLD_S` [mm], oldest first (a copy)."""
        return np.array(self._strokes)


class EpisodeMemory:
    """What one car has observed so far this episode: μ, the deepest stroke, pumping, moves.

    One observation per interval (``OBS_MU``, ``OBS_PEDAL``); an earlier time than the last
    starts a new episode. Four things the driver and the road come back to, which the
    safeguards forecast from observations only, as they do the held pedal:

    - when an ice patch ends, the grip comes back: where the present μ is below one observed
      earlier, they also forecast that earlier grip (:attr:`earlier_grip`);
    - after a release, the driver may press again as deep as before, or deeper (the
      held-out draws' worst ``noisy`` profiles did; docs/generalisation.md, fifteenth
      round): the arbiter's press scenario goes back to :attr:`peak_mm` where that is
      deeper than its usual press (:func:`agents.arbiter.scenario_strokes`);
    - a driver who pumps the pedal, easing to a trough above rest and pressing out of it
      again, comes back as deep on the next press: once :attr:`pumped`, the forecast
      refiner raises the level on each fall of the stroke, and in the interval after it,
      as it does after a reversal (:func:`agents.refiner.pump_peak`;
      docs/generalisation.md, seventeenth round);
    - a driver whose foot has just moved will move it as it did: the forecast refiner's
      move forecasts replay the stroke's recent changes between consecutive observations
      (:meth:`recent_moves_mm`; :func:`agents.refiner.move_energy`, nineteenth round).

    Attributes:
        highest: the largest μ observed this episode [-] (NaN before the first
            observation).
        present: the μ of the last observation [-].
        peak_mm: the largest stroke observed this episode [mm] (0 before the first).
        pumped: whether the stroke has risen by more than :data:`PUMP_MM` out of a trough
            above rest that lay more than :data:`PUMP_MM` below the deepest stroke before
            it, with no rest in between, this episode (a trough: the last stroke of a
            fall, the next one higher). Once set it stays set for the episode.
    """

    def __init__(self) -> None:
        """Nothing observed yet."""
        self._t_last = -np.inf
        self._seen = False
        self.highest = self.present = np.nan
        self.peak_mm = 0.0
        self.pumped = False
        self._stroke_mm = 0.0  # the last observation's
        self._falling = False
        self._trough_mm = np.inf  # the lowest trough that counts so far
        self._strokes: list[float] = []  # one per observation time, oldest first

    def __call__(self, obs: np.ndarray) -> None:
        """Add one car's observation (N_OBS,)."""
        t, mu, x = float(obs[K.OBS_T]), float(obs[K.OBS_MU]), float(obs[K.OBS_PEDAL])
        if starts_episode(t, self._t_last) or not self._seen:
            self.highest = mu
            self.peak_mm, self.pumped = 0.0, False
            self._stroke_mm, self._falling, self._trough_mm = x, False, np.inf
            self._strokes = []
        elif t == self._t_last:  # the same time again: its stroke replaced
            self._strokes.pop()
        self._strokes.append(x)
        self._t_last, self._seen = t, True
        self.highest, self.present = max(self.highest, mu), mu
        self._track_troughs(x)
        self.peak_mm = max(self.peak_mm, x)

    def _track_troughs(self, x: float) -> None:
        """Update :attr:`pumped` with the stroke ``x`` [mm] (before :attr:`peak_mm` is)."""
        last = self._stroke_mm
        if x <= 0.0:  # back at rest: the next press is a new one, not out of a trough
            self._trough_mm = np.inf
        if x < last:
            self._falling = True
        elif x > last and self._falling:  # the last stroke was a trough
            self._falling = False
            if last > 0.0 and self.peak_mm - last > PUMP_MM:
                self._trough_mm = min(self._trough_mm, last)
        self.pumped = self.pumped or x > self._trough_mm + PUMP_MM
        self._stroke_mm = x

    def recent_moves_mm(self, n: int) -> np.ndarray:
        """The stroke's last ``n`` changes from one observation to the next [mm], oldest first.

        Fewer early in the episode (none after its first observation).
        """
        return np.diff(np.asarray(self._strokes[-(n + 1):], np.float64))

    @property
    def earlier_grip(self) -> float | None:
        """The largest μ observed this episode where it is above the present one, else None."""
        return float(self.highest) if self.highest > self.present else None


class HoldPlanner:
    """In a hold under a rate limit, the level the DP on held pedals rates best (module doc).

    Args:
        model: the vehicle model, with a rate limit.
        profile: the profile the car drives (its grade, load and steering; its pedal is
            read only through the observations).
        tie_share: values within this share of a profile's best are a tie [-].

    Raises:
        ValueError: for a model without a rate limit (the DP there re-plans the whole grid
            each interval; the forecast refiner, :mod:`agents.refiner`, is built for it).
    """

    def __init__(self, model: VehicleModel, profile: Profile, tie_share: float) -> None:
        """One solver and one hold detector per car."""
        if model.max_level_step is None:
            raise ValueError("the hold planner needs a model with a rate limit; without one "
                             "use the forecast refiner (agents bc_refined, ppo_refined)")
        self.model, self.profile, self.tie_share = model, profile, tie_share
        self._solver = DPSolver(model)
        self._in_hold = HoldDetector(model.preset.sim.control_interval_s)
        self._hold_since_s: float | None = None  # when the present hold was detected
        self._t_last = -np.inf

    def __call__(self, car: Batch, proposal: int, seen: EpisodeMemory) -> int:
        """The level for car 0 of ``car``: ``proposal`` (the arbiter's) unless in a hold.

        ``seen``: the arbiter's memory of this episode, already given this observation
        (whether μ is below an earlier one).
        """
        obs = car.obs[0]
        t = float(obs[K.OBS_T])
        held = self._in_hold(t, float(obs[K.OBS_PEDAL]))
        if not held or starts_episode(t, self._t_last):
            self._hold_since_s = None
        if held and self._hold_since_s is None:
            self._hold_since_s = t
        self._t_last = t
        if (not held or seen.earlier_grip is not None
                or not MIN_SPEED_MPS <= float(obs[K.OBS_V]) <= MAX_SPEED_MPS):
            return proposal
        applied = int(car.applied[0])
        m = self.model
        levels = np.flatnonzero(feasible_levels(applied, m.n_levels, m.max_level_step))
        window = self._in_hold.window_mm
        values = np.stack([self._values(obs, float(stroke), applied, levels)
                           for stroke in (window.mean(), window.max())])
        level = hold_choice(levels, values, proposal, self.tie_share)
        assert self._hold_since_s is not None
        if level < proposal and t - self._hold_since_s < LOWER_AFTER_S - 1e-9:
            return proposal  # (LOWER_AFTER_S)
        return level

    def _values(self, obs: np.ndarray, stroke_mm: float, applied: int,
                levels: np.ndarray) -> np.ndarray:
        """Each first level's DP value on the held profile of ``stroke_mm`` [J]. (L,)."""
        p = self.profile
        t = float(obs[K.OBS_T])
        steer = None if p.steer_rad is None else np.full(2, present_value(p, p.steer_rad, t))
        held = Profile(name=f"{p.name} held", t_s=np.array([0.0, HORIZON_S]),
                       pedal_mm=np.full(2, stroke_mm), v0_mps=float(obs[K.OBS_V]),
                       mu=float(obs[K.OBS_MU]), grade_rad=p.grade_rad, load_kg=p.load_kg,
                       steer_rad=steer)
        result = self._solver.solve(held, initial_level=applied)
        return result.stage_rewards_j[0, levels] + result.value_j[1, levels]


def hold_choice(levels: np.ndarray, values: np.ndarray, proposal: int,
                tie_share: float) -> int:
    """The level the planner applies (module doc), from its candidates' values.

    Args:
        levels: the candidate levels, sorted. Shape: (L,).
        values: each candidate's value in each held profile [J]. Shape: (P, L).
        proposal: the arbiter's level.
        tie_share: values within this share of a profile's best are a tie.

    Returns:
        The level nearest ``proposal`` among those every profile rates best (within the
        tie), or, if there are none, among those of the best worst share.
    """
    best = values.max(axis=1, keepdims=True)
    every_best = (values >= best - tie_share * np.abs(best)).all(axis=0)
    if every_best.any():
        pool = levels[every_best]
    else:
        # a profile that stores nothing rates every level alike
        share = np.where(best > 0.0, values / np.where(best > 0.0, best, 1.0), 1.0).min(axis=0)
        pool = levels[share >= share.max() - tie_share]
    return int(pool[np.argmin(np.abs(pool - proposal))])
