"""EnvConfig (one place for the env's settings) and the rate limit's one rule."""

from __future__ import annotations

import json
import re

import gymnasium as gym
import numpy as np
import pytest

import regen_env
from agents.network import ActionCoding
from dp_expert.baselines import greedy_plan
from dp_expert.dp import DPSolver, backward
from regen_env import kernel as K
from regen_env.config import MODEL_FIELDS, EnvConfig
from regen_env.env import RegenBrakingEnv
from regen_env.levels import feasible_levels, kernel_max_step, reachable_levels
from regen_env.profiles import Profile, RandomProfileConfig, random_profile
from regen_env.vector_env import RegenBrakingVectorEnv

CONFIGS = [
    EnvConfig(),
    EnvConfig(max_level_step=None, n_levels=41, params={"vehicle.mass_kg": 1800.0}),
    EnvConfig(preset="paper_uncapped", profile="random", action_type="box"),
    EnvConfig(profile={"random": {"mu": [0.2, 0.4], "families": ["emergency"]}}),
    EnvConfig(profile={"name": "p", "t_s": [0.0, 2.0], "pedal_mm": [0.0, 20.0],
                       "v0_mps": 15.0}),
]


@pytest.mark.parametrize("config", CONFIGS, ids=range(len(CONFIGS)))
def test_round_trip_json_config_env_spec_config(config: EnvConfig) -> None:
    text = json.dumps(config.to_dict())
    back = EnvConfig.from_dict(json.loads(text))
    assert back == config and back.diff(config) == []
    env = gym.make(regen_env.ENV_ID, **back.to_dict())
    assert env.unwrapped.config == config
    assert EnvConfig.from_dict(env.spec.kwargs) == config
    assert json.dumps(EnvConfig.from_dict(env.spec.kwargs).to_dict()) == text


@pytest.mark.parametrize("spec, plain", [
    (np.int64(2), 2),
    ({"name": "a", "t_s": np.array([0.0, 5.0]), "pedal_mm": np.array([0.0, 30.0]),
      "mu": np.float32(0.5)}, {"name": "a", "t_s": [0.0, 5.0], "pedal_mm": [0.0, 30.0],
                               "mu": 0.5}),
], ids=["int64", "arrays"])
def test_numpy_profile_specs_have_a_json_form(spec: object, plain: object) -> None:
    # the config accepts NumPy values in a profile spec; what it writes (config.json, the
    # dataset's header, Minari's spec) must still be JSON, and read back as the same config
    data = EnvConfig(profile=spec).to_dict()  # type: ignore[arg-type]
    assert data["profile"] == plain and json.loads(json.dumps(data)) == data
    assert EnvConfig.from_dict(data) == EnvConfig(profile=plain)  # type: ignore[arg-type]


def test_the_spec_gymnasium_records_is_json_and_makes_the_same_env() -> None:
    # gym.make records its keyword arguments in env.spec as given: NumPy numbers or a
    # Profile there made spec.to_json() fail (RL Zoo and Minari save the spec)
    from gymnasium.envs.registration import EnvSpec

    from regen_env.profiles import paper_profile

    for kwargs in ({"profile": np.int64(2), "n_levels": np.int64(31),
                    "max_level_step": np.int32(5)},
                   {"profile": paper_profile(1), "params": {"vehicle.mass_kg": np.float64(1900)}}):
        env = gym.make(regen_env.ENV_ID, **kwargs)  # type: ignore[arg-type]
        again = gym.make(EnvSpec.from_json(env.spec.to_json()))
        assert env.unwrapped.config == EnvConfig(**kwargs)  # type: ignore[arg-type]
        assert again.unwrapped.config.to_dict() == env.unwrapped.config.to_dict()
    vec = gym.make_vec(regen_env.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point",
                       profile=np.int64(3), n_levels=np.int64(31))
    assert vec.spec is not None
    assert json.loads(vec.spec.to_json())["kwargs"] | {"profile": 3, "n_levels": 31} == (
        json.loads(vec.spec.to_json())["kwargs"])


def test_the_env_signatures_read_their_defaults_from_the_config() -> None:
    for env in (RegenBrakingEnv(), RegenBrakingVectorEnv(2)):
        assert env.config == EnvConfig()
        assert env.n_levels == EnvConfig.n_levels
        assert env.model.max_level_step == EnvConfig.max_level_step


def test_diff_names_fields_and_parameter_paths() -> None:
    a = EnvConfig(params={"vehicle.mass_kg": 1800.0, "tire.long_stiffness_front_n": 1e5})
    b = EnvConfig(max_level_step=None, params={"vehicle.mass_kg": 1900.0}, profile=2)
    assert a.diff(b) == ["profile", "max_level_step", "params.tire.long_stiffness_front_n",
                         "params.vehicle.mass_kg"]
    assert a.diff(b, MODEL_FIELDS) == ["params.tire.long_stiffness_front_n",
                                       "params.vehicle.mass_kg", "max_level_step"]
    text = a.describe_diff(b, ("params",))
    assert "params.vehicle.mass_kg: 1800.0 vs 1900.0" in text
    assert "params.tire.long_stiffness_front_n: 100000.0 vs None" in text


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"preset": 3}, "preset"),
    ({"n_levels": 1}, "n_levels"),
    ({"max_level_step": 0}, "max_level_step"),
    ({"action_type": "multi"}, "action_type"),
    ({"params": {"vehicle.mas_kg": 1.0}}, re.escape("vehicle.mas_kg")),
    ({"params": [1, 2]}, "params"),
    ({"profile": {"random": {"mu": [0.5, 0.2]}}}, "mu"),
    ({"profile": {"random": {"speed": [1, 2]}}}, "speed"),
    ({"profile": "nope"}, "'nope'"),
])
def test_bad_settings_raise_naming_the_field(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        EnvConfig(**kwargs)


def test_from_dict_rejects_unknown_fields() -> None:
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['max_levelstep'\]"):
        EnvConfig.from_dict({"max_levelstep": 3})


def test_random_profile_settings_reach_the_generator() -> None:
    # profile={"random": {...}} draws from the generator with those settings, the same
    # draws as random_profile with that RandomProfileConfig and the env's seed.
    spec = {"random": {"mu": [0.2, 0.3], "families": ["creep"]}}
    env = RegenBrakingEnv(profile=spec)
    env.reset(seed=5)
    expected = random_profile(np.random.default_rng(5),
                              RandomProfileConfig(mu=(0.2, 0.3), families=("creep",)))
    assert isinstance(env.profile, Profile)
    assert env.profile == expected and 0.2 <= env.profile.mu <= 0.3
    assert env.profile.name.startswith("random_creep")


# --- the rate limit's one rule -------------------------------------------------------------
def _cases(seed: int, n_cases: int = 60):
    rng = np.random.default_rng(seed)
    for _ in range(n_cases):
        n = int(rng.integers(2, 40))
        d = None if rng.random() < 0.25 else int(rng.integers(1, 6))
        yield int(rng.integers(0, n)), d, n


def test_every_mask_and_transition_agrees_with_feasible_levels() -> None:
    for applied, d, n in _cases(0):
        rule = feasible_levels(applied, n, d)
        hand = np.ones(n, bool) if d is None else np.abs(np.arange(n) - applied) <= d
        np.testing.assert_array_equal(rule, hand)
        # the kernel's rate limit applies exactly the feasible levels
        applied_by_kernel = [K.rate_limit(c, applied, n, kernel_max_step(d))
                             for c in range(-3, n + 3)]
        assert set(applied_by_kernel) == set(np.flatnonzero(rule))
        # the env's and the vector env's masks
        env = RegenBrakingEnv(n_levels=n, max_level_step=d)
        env.reset(options={"initial_level": applied})
        np.testing.assert_array_equal(env.action_masks(), rule)
        venv = RegenBrakingVectorEnv(2, n_levels=n, max_level_step=d)
        venv.reset()
        venv._batch.applied[:] = applied
        np.testing.assert_array_equal(venv.action_masks(), np.stack([rule, rule]))
        # the policy's action masks, in both codings, map onto the same levels
        obs = np.zeros(K.N_OBS, np.float32)
        obs[K.OBS_LEVEL] = applied / (n - 1)
        for delta in (True, False):
            coding = ActionCoding(n, d, delta)
            actions = np.flatnonzero(coding.masks(obs))
            levels = coding.to_level(actions, np.repeat(obs[None], actions.size, axis=0))
            np.testing.assert_array_equal(np.sort(levels), np.flatnonzero(rule))
        # the DP's backward recursion decides within the rule
        rewards = np.random.default_rng(applied).normal(size=(3, n))
        _, decision = backward(rewards, kernel_max_step(d))
        assert rule[decision[0, applied]]


def test_reachable_levels_is_the_rule_stage_after_stage() -> None:
    for applied, d, n in _cases(1, 30):
        reach = reachable_levels(6, n, d, applied)
        current = np.zeros(n, bool)
        current[applied] = True
        for k in range(6):
            current = feasible_levels(np.flatnonzero(current), n, d).any(axis=0)
            np.testing.assert_array_equal(reach[k], current)


def test_the_dp_and_greedy_move_within_the_rule() -> None:
    prof = Profile("p", np.array([0.0, 1.0, 4.0]), np.array([0.0, 30.0, 30.0]))
    for d in (1, 3, None):
        model = EnvConfig(n_levels=31, max_level_step=d).model
        for plan in (DPSolver(model).solve(prof).plan, greedy_plan(model, prof)):
            previous = np.concatenate([[0], plan[:-1]])
            masks = feasible_levels(previous, 31, d)
            assert np.all(masks[np.arange(plan.size), plan])


def test_training_draws_from_the_configured_mixture(tmp_path) -> None:
    from agents.dataset import build_dataset, load_dataset
    from regen_env.profiles import random_profiles

    fixed = EnvConfig(profile=1)
    assert fixed.randomised().profile == "random" and fixed.generator == RandomProfileConfig()
    mixture = EnvConfig(profile={"random": {"families": ["taps", "late_press"]}})
    assert mixture.randomised() is mixture
    assert mixture.generator.families == ("taps", "late_press")
    path = build_dataset(tmp_path / "d.npz", 2, 11, mixture, workers=1)
    demos = load_dataset(path)
    assert demos.env == mixture
    profiles = demos.profiles()  # regenerated from the stored env's generator
    assert profiles == random_profiles(2, 11, mixture.generator)
    assert {p.family for p in profiles} <= {"taps", "late_press"}


def test_ppo_can_train_on_a_broader_mixture_than_the_demonstrations() -> None:
    from train.pipeline import config_from_dict

    base = config_from_dict({"env": {"max_level_step": 3}})
    assert base.ppo_env == base.env.randomised()  # None: the env's own generator
    broad = config_from_dict({"env": {"max_level_step": 3}, "ppo_profile": {
        "random": {"families": ["ramp_hold", "descent", "taps"]}}})
    assert broad.ppo_env.generator.families == ("ramp_hold", "descent", "taps")
    assert broad.env.generator.families != broad.ppo_env.generator.families
    assert not broad.ppo_env.diff(broad.env, MODEL_FIELDS)  # the same car and levels
    with pytest.raises(ValueError, match=r"ppo_profile: .*families .*got \('glacier',\)"):
        config_from_dict({"ppo_profile": {"random": {"families": ["glacier"]}}})


def test_bc_seeds_default_to_three_under_a_rate_limit_and_one_without() -> None:
    from train.pipeline import config_from_dict

    assert config_from_dict({}).env.max_level_step == 3 and config_from_dict({}).seeds == (
        0, 1, 2)
    free = config_from_dict({"env": {"max_level_step": None}})
    assert free.bc_seeds is None and free.seeds == (0,)
    assert config_from_dict({"env": {"max_level_step": None}, "bc_seeds": [4, 5]}
                            ).seeds == (4, 5)
    with pytest.raises(ValueError, match=r"bc_seeds: need at least one entry"):
        config_from_dict({"bc_seeds": []})


# --- TrainConfig's YAML fields: checked on load, before any work ----------------------------
INF, NAN = float("inf"), float("nan")
TRAIN_ROWS = [
    ({"policy": {"hidden": [-4]}}, "config.policy.hidden: must be a non-empty list of integers"),
    ({"policy": {"hidden": []}}, "config.policy.hidden: must be a non-empty list"),
    ({"policy": {"hidden": [128, 0]}}, "config.policy.hidden: must be a non-empty list"),
    ({"bc": {"policy": {"hidden": [0]}}}, "config.bc.policy.hidden: must be a non-empty list"),
    ({"bc": {"learning_rate": INF}}, "config.bc.learning_rate: must be finite and > 0, got inf"),
    ({"bc": {"value_coef": INF}}, "config.bc.value_coef: must be finite and >= 0, got inf"),
    ({"bc": {"visited_weight": INF}}, "config.bc.visited_weight: must be finite and >= 0"),
    ({"bc": {"q_temperature_kj": INF}}, "config.bc.q_temperature_kj: must be finite and > 0"),
    ({"ppo": {"learning_rate": INF}}, "ppo.learning_rate: must be finite and > 0, got inf"),
    ({"ppo": {"clip_range": INF}}, "ppo.clip_range: must be finite and > 0, got inf"),
    ({"ppo": {"ent_coef": INF}}, "ppo.ent_coef: must be finite and >= 0, got inf"),
    ({"ppo": {"anchor_coef": INF}}, "ppo.anchor_coef: must be finite and >= 0, got inf"),
    ({"ppo": {"min_gain": NAN}}, "ppo.min_gain: must be finite, got nan"),
    ({"ppo": {"min_gain": INF}}, "ppo.min_gain: must be finite, got inf"),
    ({"ppo": {"target_kl": 0}}, "ppo.target_kl: must be finite and > 0 or null"),
    ({"ppo": {"target_kl": INF}}, "ppo.target_kl: must be finite and > 0 or null"),
    ({"ppo": {"batch_size": 100000}}, "ppo.batch_size: must be in [2, ppo.n_envs x "
                                      "ppo.n_steps = 32 x 64 = 2048], got 100000"),
    ({"ppo": {"batch_size": 1}}, "ppo.batch_size: must be in [2, "),
    ({"scratch_learning_rate": INF}, "scratch_learning_rate: must be finite and > 0, got inf"),
    ({"scratch_learning_rate": 0}, "scratch_learning_rate: must be finite and > 0, got 0.0"),
    ({"bc_q_temperatures_kj": [0]}, "bc_q_temperatures_kj: each must be finite and > 0 or null"),
    ({"bc_q_temperatures_kj": [None, INF]}, "bc_q_temperatures_kj: each must be finite"),
    ({"bc_q_temperatures_kj": [0.3, 0.3]}, "bc_q_temperatures_kj: each value once"),
    ({"bc_seeds": [-1]}, "bc_seeds: each must be >= 0, got -1"),
    ({"bc_seeds": [1, 1]}, "bc_seeds: each value once, got [1, 1]"),
]


@pytest.mark.parametrize(("data", "names"), TRAIN_ROWS, ids=[str(r[0]) for r in TRAIN_ROWS])
def test_train_config_ranges_are_checked_on_load(data: dict, names: str) -> None:
    from train.pipeline import config_from_dict

    with pytest.raises(ValueError, match=re.escape(names)):
        config_from_dict(data)


def test_train_config_edges_that_stay_allowed() -> None:
    from train.pipeline import config_from_dict

    cfg = config_from_dict({"ppo": {"target_kl": None, "batch_size": 2048, "ent_coef": 0,
                                    "min_gain": -1.0},  # < 0: the final policy is kept
                            "bc_q_temperatures_kj": [None, 0.3], "bc_seeds": [0]})
    assert cfg.ppo.target_kl is None and cfg.ppo.batch_size == 2048


def test_yaml_infinity_and_binary_config_files_are_named(tmp_path) -> None:
    from train.pipeline import load_config

    (tmp_path / "inf.yaml").write_text("ppo:\n  ent_coef: .inf\n")
    with pytest.raises(ValueError, match=re.escape("ppo.ent_coef: must be finite")):
        load_config(tmp_path / "inf.yaml")
    (tmp_path / "blob.yaml").write_bytes(b"bc:\n  epochs: \xff\xfe\x00\x01\n")
    with pytest.raises(ValueError, match=re.escape(f"config {tmp_path / 'blob.yaml'}: is not "
                                                   f"UTF-8 text (byte 14)")):
        load_config(tmp_path / "blob.yaml")


@pytest.mark.parametrize("hidden", [(-4,), (), (0,), (64, True), (1.5,), "64", None])
def test_policy_config_refuses_a_bad_layout(hidden) -> None:
    from agents.network import PolicyConfig

    with pytest.raises(ValueError, match=r"policy.hidden: must be a non-empty list of integers"):
        PolicyConfig(hidden=hidden)


def test_policy_config_keeps_good_layouts_as_tuples_of_int() -> None:
    from agents.network import PolicyConfig

    cfg = PolicyConfig(hidden=[np.int64(32), 16])  # type: ignore[arg-type]
    assert cfg.hidden == (32, 16) and all(type(w) is int for w in cfg.hidden)
    assert hash(cfg) == hash(PolicyConfig(hidden=(32, 16)))
    with pytest.raises(ValueError, match="policy.delta_actions: must be true or false"):
        PolicyConfig(delta_actions=1)  # type: ignore[arg-type]


@pytest.mark.parametrize("text, key, line", [
    ("dataset_episodes: 4\ndataset_episodes: 8\n", "dataset_episodes", 2),
    ("ppo:\n  learning_rate: 0.001\n  n_epochs: 4\n  learning_rate: 0.1\n", "learning_rate", 4)])
def test_a_config_key_given_twice_is_refused_naming_it(tmp_path, text: str, key: str,
                                                       line: int) -> None:
    # PyYAML alone keeps the last one silently
    from train.pipeline import load_config

    path = tmp_path / "twice.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=rf"config .*twice\.yaml: .*key '{key}' given twice "
                                         rf"\(line {line}\)"):
        load_config(path)
    path.write_text(text.rsplit("\n", 2)[0] + "\n")  # without the repeat: loads
    load_config(path)


@pytest.mark.parametrize("config, field, value", [
    ("ppo", "n_epochs", True), ("bc", "epochs", True), ("bc", "batch_size", 2.5)])
def test_a_bool_or_fraction_is_not_a_count(config: str, field: str, value: object) -> None:
    # True < 1 is False: a bare >= 1 check took True as one epoch
    from agents.bc import BCConfig
    from agents.ppo import PPOConfig

    make = {"ppo": PPOConfig, "bc": BCConfig}[config]
    with pytest.raises(ValueError, match=f"{config}.{field}: must be an integer >= 1"):
        make(**{field: value})
