# RL Zoo (rl_zoo3) hyperparameters for regen_env/RegenBraking-v0, one entry per algorithm
# file. Use: python -m rl_zoo3.train --algo ppo --env regen_env/RegenBraking-v0 \
#   --gym-packages regen_env --conf-file "$(python -c 'import regen_env.zoo as z; print(z.PPO)')" \
#   --eval-env-kwargs profile:"'random'" reward_scale:0.01
# (RL Zoo's evaluation env takes --eval-env-kwargs only, not env_kwargs below.)
# Random profiles, rewards scaled to ~0.2 per step (the value loss of RL Zoo's defaults is
# ~2e4 on raw kJ), discrete levels (plain PPO: no action masks; the env applies its rate
# limit to whatever level is asked).
regen_env/RegenBraking-v0:
  env_wrapper: []
  normalize: false
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  n_steps: 256
  batch_size: 256
  gae_lambda: 0.95
  gamma: 0.99
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: !!float 3e-4
  clip_range: 0.2
  env_kwargs:
    profile: random
    reward_scale: 0.01
