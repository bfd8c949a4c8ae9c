"""PPO from RLlib on RegenBraking-v0, with remote env runners and the rate limit's masks.

Run it in the RLlib environment (RLlib pins its own Gymnasium; docs/integrations.md):

    python examples/rllib_ppo.py --iterations 20            # masked, 2 env runners
    python examples/rllib_ppo.py --plain --address auto     # plain PPO on a running cluster

It prints one JSON line per training iteration, then a check of the masking: the logits
of the levels the rate limit cannot reach must be RLlib's FLOAT_MIN, so the policy never
samples them. ``tests/test_rllib.py`` runs it for two small iterations.
"""

from __future__ import annotations

import argparse
import json

import ray
import torch

from regen_env.rllib import masked_env, ppo_config


def masked_logits_are_floored(algo, n_obs: int = 30) -> tuple[int, float]:
    """(observations with a blocked level, largest logit of a blocked level), greedy run."""
    env = masked_env({"profile": "random", "max_level_step": 3})
    module = algo.get_module()
    obs, _ = env.reset(seed=4)
    worst, seen = -float("inf"), 0
    for _ in range(n_obs):
        batch = {"obs": {k: torch.as_tensor(v)[None] for k, v in obs.items()}}
        logits = module.forward_inference(batch)["action_dist_inputs"][0]
        blocked = torch.as_tensor(obs["action_mask"]) == 0
        if blocked.any():
            seen += 1
            worst = max(worst, float(logits[blocked].max()))
        obs, _, terminated, truncated, _ = env.step(int(torch.argmax(logits)))
        if terminated or truncated:
            obs, _ = env.reset()
    return seen, worst


def main() -> None:
    """Train, print the iterations and the mask check."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=20)
    parser.add_argument("--env-runners", type=int, default=2)
    parser.add_argument("--batch", type=int, default=4000, help="env steps per iteration")
    parser.add_argument("--plain", action="store_true", help="no masks (plain PPO)")
    parser.add_argument("--address", help="an existing Ray cluster ('auto'); default: local")
    args = parser.parse_args()
    ray.init(address=args.address, include_dashboard=False, log_to_driver=False)
    config = ppo_config(masked=not args.plain, num_env_runners=args.env_runners,
                        train_batch_size_per_learner=args.batch,
                        minibatch_size=min(128, args.batch), num_epochs=4)
    config = config.env_runners(rollout_fragment_length="auto")
    algo = config.build_algo()
    for i in range(args.iterations):
        runners = algo.train()["env_runners"]
        print(json.dumps({"iteration": i,
                          "env_steps": int(runners["num_env_steps_sampled_lifetime"]),
                          "episodes": int(runners["num_episodes_lifetime"]),
                          "episode_return_mean": float(runners["episode_return_mean"])}))
    if not args.plain:
        n, worst = masked_logits_are_floored(algo)
        print(json.dumps({"mask_check_observations": n, "max_masked_logit": worst}))
    algo.stop()
    ray.shutdown()


if __name__ == "__main__":
    main()
