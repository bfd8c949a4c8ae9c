"""DP demonstrations: the DP solved on random profiles, replayed in the env, recorded.

The dataset is one NPZ file (readable without the ``data`` extra) holding every transition
of every episode, plus a JSON header with the format version, the env's config
(:meth:`regen_env.config.EnvConfig.to_dict`), the observation layout and the number of
off-path labels per stage. It is written to a temporary file and renamed, and its header
carries a SHA-256 of the arrays, so an interrupted or altered file never loads as complete.
:func:`export_minari` writes the same episodes as a Minari dataset (``data`` extra).

Arrays (T transitions in E episodes): ``obs`` (T, N_OBS) float32, ``actions`` (T,) int64,
``rewards`` (T,) float32 [kJ], ``terminations`` / ``truncations`` (T,) bool,
``episode_starts`` (E + 1,) int64 offsets, ``dp_kj`` (E,) the DP's energy per episode,
``final_obs`` (E, N_OBS) the observation after each episode's last step. The rate-feasible
levels of a state are not stored: they follow from its observation's applied level
(:func:`regen_env.levels.feasible_levels`, the env's own rule).

Action values (``q_kj``, (T, N) float32 [kJ]): for the stage of each transition, the DP's
value of applying level j in it, Q_k(j) = R_k(j) + V_{k+1}(j) (stage reward plus the optimal
value of what follows, from the DP's last evaluation); ``Q_UNREACHABLE_KJ`` where the cell is
unreachable from the initial level. The regret of any action, max Q - Q, is what
cost-sensitive BC weighs (``agents.policy``): it tells which actions are as good as the DP's
(ties), not only which one the DP happened to pick.

Off-path labels (``aug_obs``, ``aug_actions``; A rows, not transitions): the DP's decision table
knows the optimal next level from *every* previous level, not only the plan's. For each stage,
``AUGMENT_PER_STAGE`` reachable previous levels are drawn, the stage's observation is given that
level (the rest of the state barely depends on the split) and labelled with the table's decision.
Behaviour cloning on them shows the policy states off the DP's path (the DAgger idea, with the
labels for free; ``BCConfig.off_path_weight`` says when BC uses them). ``aug_rows`` (A,) int64 is
the transition (same episode and stage) whose ``q_kj`` row holds their action values.

The header also records the seed of the episodes' profiles (``Demonstrations.profiles``), so
BC can drive them again with its own policy and label the states it visits (true DAgger,
``agents.policy.visited_states``). Fixed profiles recorded after the random ones (e.g. a
drive cycle's braking events, ``TrainConfig.demo_cycles``) are stored whole in the header
(``extra_profiles``, their ``Profile.to_dict`` forms).
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.backends import map_chunks
from dp_expert.dp import INFEASIBLE_J, DPSolver
from regen_env import kernel as K
from regen_env.atomic import atomic_write
from regen_env.config import EnvConfig
from regen_env.env import OBSERVATION_NAMES, RegenBrakingEnv
from regen_env.levels import reachable_levels
from regen_env.profiles import Profile, random_profiles

FORMAT_VERSION = 4
"""Bumped whenever the arrays or their meaning change; loading another version fails (4: the
header holds the whole env config and the off-path labels per stage)."""

ARRAY_KEYS = ("obs", "actions", "rewards", "terminations", "truncations", "episode_starts",
              "dp_kj", "final_obs", "q_kj", "aug_obs", "aug_actions", "aug_rows")

AUGMENT_PER_STAGE = 8
"""Off-path states labelled per stage from the DP's decision table (see the module doc)."""

Q_UNREACHABLE_KJ = -1e9
"""``q_kj`` of a cell the DP cannot reach [kJ]: finite, far below any real value."""


@dataclass(frozen=True)
class Demonstrations:
    """A loaded dataset (arrays in the module docstring)."""

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    episode_starts: np.ndarray
    dp_kj: np.ndarray
    final_obs: np.ndarray
    q_kj: np.ndarray
    aug_obs: np.ndarray
    aug_actions: np.ndarray
    aug_rows: np.ndarray
    env: EnvConfig
    """The env that produced it."""
    augment_per_stage: int = AUGMENT_PER_STAGE
    """Off-path labels drawn per stage (at most; fewer where fewer levels are reachable)."""
    profile_seed: int | None = None
    """Seed of ``random_profiles(n_episodes, profile_seed, env.generator)``, the episodes'
    profiles in order (None: not recorded, e.g. a dataset written before it was)."""
    path: str | None = None
    """The file it was loaded from (named in error messages)."""
    extra_profiles: tuple[Profile, ...] = ()
    """Fixed profiles recorded after the random ones, in order: the last episodes."""

    @property
    def n_episodes(self) -> int:
        """Number of episodes E."""
        return self.episode_starts.size - 1

    def profiles(self) -> list[Profile]:
        """The episodes' pedal profiles: regenerated from ``profile_seed``, then the extras.

        Raises:
            ValueError: if the seed is not recorded, or the regenerated profiles do not
                start where the episodes do (another generator version).
        """
        where = f"dataset {self.path or '(not from a file)'}"
        if self.profile_seed is None:
            raise ValueError(f"{where}: its profiles are not recorded (no profile seed); "
                             "rebuild it with regen dataset, or use no DAgger rounds")
        n_random = self.n_episodes - len(self.extra_profiles)
        profiles = [*random_profiles(n_random, self.profile_seed, self.env.generator),
                    *self.extra_profiles]
        first = self.obs[self.episode_starts[:-1]]
        v0 = np.array([p.v0_mps for p in profiles], np.float32)
        if not np.allclose(first[:, K.OBS_V], v0, rtol=1e-5):
            raise ValueError(f"{where}: random_profiles({n_random}, "
                             f"{self.profile_seed}) does not regenerate its profiles "
                             "(another generator version); rebuild it with regen dataset")
        return profiles

    def returns_to_go(self, gamma: float) -> np.ndarray:
        """Discounted return from each transition to its episode's end. Shape: (T,)."""
        out = np.empty(self.rewards.size, np.float64)
        for e in range(self.n_episodes):
            acc = 0.0
            for t in range(self.episode_starts[e + 1] - 1, self.episode_starts[e] - 1, -1):
                acc = float(self.rewards[t]) + gamma * acc
                out[t] = acc
        return out


def record_episode(env: RegenBrakingEnv, profile: Profile,
                   seed: int = 0) -> dict[str, np.ndarray]:
    """Solve the DP for a profile and replay its plan, recording every transition.

    Also draws the off-path labels of the module docstring (seeded by ``seed``).
    """
    result = DPSolver(env.model).solve(profile)
    plan = result.plan
    q_kj = action_values_kj(result.stage_rewards_j, result.value_j)
    obs, _ = env.reset(options={"profile": profile})
    aug = OffPathLabels(env, result.decision, seed)
    rec: dict[str, list] = {k: [] for k in ("obs", "actions", "rewards", "terminations",
                                            "truncations")}
    for k, level in enumerate(plan):
        aug.add(k, obs)
        rec["obs"].append(obs)
        obs, reward, terminated, truncated, _ = env.step(int(level))
        for key, val in (("actions", int(level)), ("rewards", reward),
                         ("terminations", terminated), ("truncations", truncated)):
            rec[key].append(val)
        if terminated or truncated:
            break
    out = {k: np.asarray(v) for k, v in rec.items()}
    out["final_obs"] = obs
    out["q_kj"] = q_kj[:out["actions"].size]
    return out | aug.arrays()


def action_values_kj(stage_rewards_j: np.ndarray, value_j: np.ndarray) -> np.ndarray:
    """The DP's action values Q_k(j) = R_k(j) + V_{k+1}(j) in kJ (eq. 29's maximand).

    Unreachable cells get ``Q_UNREACHABLE_KJ``. Shape: (K, N), float32.
    """
    q = (stage_rewards_j + value_j[1:]) * 1e-3
    return np.where(stage_rewards_j <= INFEASIBLE_J / 2, Q_UNREACHABLE_KJ, q).astype(np.float32)


@dataclass
class OffPathLabels:
    """Collects the DP decision-table labels of off-path states, stage by stage."""

    env: RegenBrakingEnv
    decision: np.ndarray
    seed: int
    obs: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    stages: list = field(default_factory=list)

    def add(self, k: int, obs: np.ndarray) -> None:
        """Label AUGMENT_PER_STAGE reachable previous levels at stage k."""
        n, d = self.env.n_levels, self.env.model.max_level_step
        rng = np.random.default_rng([self.seed, k])
        # the previous levels reachable from level 0 (a prefix of the levels)
        reach = 1 if k == 0 else int(reachable_levels(k, n, d, 0)[-1].sum())
        for i in rng.choice(reach, size=min(AUGMENT_PER_STAGE, reach), replace=False):
            o = obs.copy()
            o[K.OBS_LEVEL] = i / (n - 1)
            self.obs.append(o)
            self.actions.append(int(self.decision[k, i]))
            self.stages.append(k)

    def arrays(self) -> dict[str, np.ndarray]:
        """The labels as dataset arrays."""
        n_obs = len(OBSERVATION_NAMES)
        return {"aug_obs": np.asarray(self.obs, np.float32).reshape(-1, n_obs),
                "aug_actions": np.asarray(self.actions, np.int64),
                "aug_stages": np.asarray(self.stages, np.int64)}


def _record_chunk(args: tuple[dict[str, Any], list[tuple[int, dict]]]
                  ) -> list[dict[str, np.ndarray]]:
    env_dict, profiles = args
    env = RegenBrakingEnv(**env_dict)
    return [record_episode(env, Profile.from_dict(p), seed=i) for i, p in profiles]


def build_dataset(path: str | os.PathLike, n_episodes: int, seed: int,
                  env: EnvConfig | None = None, workers: int = 2,
                  progress: Callable[[int], None] | None = None, backend: str = "local",
                  address: str | None = None, extra_profiles: Sequence[Profile] = ()) -> Path:
    """Record DP demonstrations on ``random_profiles(n_episodes, seed, env.generator)``.

    ``extra_profiles`` (e.g. a drive cycle's braking events) are recorded after them, each
    DP-labelled the same way; ``progress`` then counts them too.

    Episodes are solved in chunks of 8 on ``backend`` (:func:`agents.backends.map_chunks`:
    ``"local"``, ``workers`` processes that exit if this process is killed, or ``"ray"``,
    a local Ray instance or the cluster at ``address``); the file is the same bytes on
    every backend. A fixed profile of ``env`` is replaced by the default generator;
    generator settings (``{"random": {...}}``) are kept, and are the episodes'
    distribution. Returns the path written.
    """
    env = (env or EnvConfig()).randomised()
    extra = tuple(extra_profiles)
    for p in extra:
        env.model.check_source(p)  # the env's own checks, before any DP is solved
    profiles = [(seed * 100_003 + i, p.to_dict()) for i, p in enumerate(
        [*random_profiles(n_episodes, seed, env.generator), *extra])]
    chunks = [(env.to_dict(), profiles[i:i + 8]) for i in range(0, len(profiles), 8)]
    done = map_chunks(_record_chunk, chunks, backend, workers, address,
                      progress=(lambda chunk: progress(len(chunk))) if progress else None,
                      describe=lambda c: "profiles " + ", ".join(p["name"] for _, p in c[1]))
    episodes = [episode for chunk in done for episode in chunk]
    return save_dataset(path, episodes, env, profile_seed=seed, extra_profiles=extra)


def save_dataset(path: str | os.PathLike, episodes: Sequence[dict[str, np.ndarray]],
                 env: EnvConfig, profile_seed: int | None = None,
                 extra_profiles: Sequence[Profile] = ()) -> Path:
    """Write episodes atomically with a checksummed header; return the path.

    ``profile_seed``: the episodes are ``random_profiles(len(episodes) - len(extra_profiles),
    profile_seed, env.generator)`` in order, then ``extra_profiles``
    (``Demonstrations.profiles``; DAgger rollouts replay them).
    """
    if len(extra_profiles) > len(episodes):
        raise ValueError(f"extra_profiles: {len(extra_profiles)} profiles for "
                         f"{len(episodes)} episodes")
    lengths = [ep["actions"].size for ep in episodes]
    starts = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    arrays: dict[str, np.ndarray] = {
        "obs": np.concatenate([ep["obs"] for ep in episodes]).astype(np.float32),
        "actions": np.concatenate([ep["actions"] for ep in episodes]).astype(np.int64),
        "rewards": np.concatenate([ep["rewards"] for ep in episodes]).astype(np.float32),
        "terminations": np.concatenate([ep["terminations"] for ep in episodes]).astype(bool),
        "truncations": np.concatenate([ep["truncations"] for ep in episodes]).astype(bool),
        "episode_starts": starts,
        "dp_kj": np.array([float(ep["rewards"].sum()) for ep in episodes]),
        "final_obs": np.stack([ep["final_obs"] for ep in episodes]).astype(np.float32),
        "q_kj": np.concatenate([ep["q_kj"] for ep in episodes]).astype(np.float32),
        "aug_obs": np.concatenate([ep["aug_obs"] for ep in episodes]).astype(np.float32),
        "aug_actions": np.concatenate([ep["aug_actions"] for ep in episodes]).astype(
            np.int64),
        "aug_rows": np.concatenate([
            start + ep["aug_stages"] for start, ep in zip(starts, episodes, strict=False)
        ]).astype(np.int64),
    }
    header = {"format": "regen-demonstrations", "version": FORMAT_VERSION,
              "env": env.to_dict(), "observation_names": list(OBSERVATION_NAMES),
              "augment_per_stage": AUGMENT_PER_STAGE, "profile_seed": profile_seed,
              "extra_profiles": [p.to_dict() for p in extra_profiles],
              "sha256": _digest(arrays)}
    return atomic_write(path, lambda fh: np.savez_compressed(
        fh, header=np.array(json.dumps(header)), **arrays))  # type: ignore[arg-type]


def _digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for key in ARRAY_KEYS:
        h.update(key.encode())
        h.update(np.ascontiguousarray(arrays[key]).tobytes())
    return h.hexdigest()


def load_dataset(path: str | os.PathLike) -> Demonstrations:
    """Load and verify a dataset.

    Raises:
        ValueError: naming the file, if it is missing, not ours, of another version, or
            incomplete/altered (checksum mismatch).
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"dataset {p}: " + ("a directory; regen train writes DIR/dataset.npz"
                                              if p.is_dir() else "file not found"))
    try:
        with np.load(p, allow_pickle=False) as data:
            header = json.loads(str(data["header"]))
            arrays = {k: data[k] for k in ARRAY_KEYS}
    except Exception as exc:  # zip/format errors, missing arrays: not a complete dataset
        raise ValueError(f"dataset {p}: not a readable regen dataset, the .npz regen dataset "
                         f"writes ({type(exc).__name__})") from exc
    if not isinstance(header, dict) or header.get("format") != "regen-demonstrations":
        raise ValueError(f"dataset {p}: not a regen demonstrations file")
    if header.get("version") != FORMAT_VERSION:
        raise ValueError(f"dataset {p}: format version {header.get('version')}, this code "
                         f"reads version {FORMAT_VERSION}; rebuild it with regen dataset")
    if header.get("observation_names") != list(OBSERVATION_NAMES):
        raise ValueError(f"dataset {p}: recorded with another observation layout")
    if header.get("sha256") != _digest(arrays):
        raise ValueError(f"dataset {p}: checksum mismatch (incomplete or altered file)")
    seed = header.get("profile_seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise ValueError(f"dataset {p}: header's profile_seed is not an integer (altered file)")
    missing = [k for k in ("env", "augment_per_stage") if k not in header]
    if missing or isinstance(header["augment_per_stage"], bool) \
            or not isinstance(header["augment_per_stage"], int):
        raise ValueError(f"dataset {p}: header without a valid "
                         f"{', '.join(missing) or 'augment_per_stage'} (altered file)")
    return Demonstrations(**arrays, env=EnvConfig.from_dict(header["env"], f"dataset {p}: env"),
                          augment_per_stage=header["augment_per_stage"],
                          profile_seed=seed, path=str(p),
                          extra_profiles=_extra_profiles(header, p))


def _extra_profiles(header: dict[str, Any], path: Path) -> tuple[Profile, ...]:
    """The header's fixed profiles (none in a file written before they were recorded)."""
    try:
        return tuple(Profile.from_dict(d) for d in header.get("extra_profiles", []))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"dataset {path}: extra_profiles: {exc}") from exc


def check_minari_id(dataset_id: str) -> None:
    """Refuse an id Minari would refuse, before the DP runs (``regen dataset --minari``).

    Minari checks only when it writes, after the dataset is built, and leaves an empty
    ``ID/data`` folder behind. Its rule: ``(NAMESPACE/)NAME-vVERSION``
    (``minari.dataset.minari_dataset.DATASET_ID_RE``; without the version its
    ``parse_dataset_id`` fails), and an existing dataset is never overwritten.

    Raises:
        ValueError: for an id that breaks the rule, one that exists, or no Minari.
    """
    try:
        from minari.dataset.minari_dataset import DATASET_ID_RE
        from minari.storage.datasets_root_dir import get_dataset_path
    except ImportError as exc:
        raise ValueError("minari: needs Minari: pip install 'regen-env[data]'") from exc
    match = DATASET_ID_RE.fullmatch(dataset_id)
    if match is None or match.group("version") is None:
        raise ValueError(f"minari: {dataset_id!r} is not a Minari dataset id: "
                         f"(NAMESPACE/)NAME-vVERSION, e.g. regen/dp-v0 (letters, digits, "
                         f"- and _)")
    path = get_dataset_path(dataset_id)
    if path.exists():
        raise ValueError(f"minari: dataset {dataset_id} already exists ({path}); Minari "
                         f"never overwrites one: use another name or version")


def export_minari(demos: Demonstrations, dataset_id: str) -> Any:
    """Write the demonstrations as a local Minari dataset (needs the ``data`` extra).

    The dataset lives under ``MINARI_DATASETS_PATH`` (or Minari's default root); the env is
    stored by its registered id and keyword arguments (``recover_environment()`` builds it),
    and every episode's profile in the episode's ``options``, so
    ``env.reset(options=metadata["options"])`` replays the episode exactly.
    """
    check_minari_id(dataset_id)
    import gymnasium as gym
    import minari
    from minari.data_collector import EpisodeBuffer

    import regen_env

    env = gym.make(regen_env.ENV_ID, **demos.env.to_dict())
    buffers = []
    for e, profile in enumerate(demos.profiles()):
        a, b = demos.episode_starts[e], demos.episode_starts[e + 1]
        obs = np.concatenate([demos.obs[a:b], demos.final_obs[e:e + 1]])  # T + 1
        buffers.append(EpisodeBuffer(id=e, options={"profile": profile.to_dict()},
                                     observations=obs, actions=demos.actions[a:b],
                                     rewards=demos.rewards[a:b],
                                     terminations=demos.terminations[a:b],
                                     truncations=demos.truncations[a:b], infos={}))
    with warnings.catch_warnings():  # Minari nags about author/permalink metadata
        warnings.simplefilter("ignore", UserWarning)
        return minari.create_dataset_from_buffers(
            dataset_id=dataset_id, buffer=buffers, env=env, algorithm_name="regen DP",
            description="DP demonstrations of regen_env/RegenBraking-v0")
