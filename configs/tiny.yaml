# A minutes-long run for CI and smoke tests: every stage, tiny budgets.
dataset_episodes: 16
validation_episodes: 4
selection_episodes: 4
workers: 1
bc:
  epochs: 3
ppo:
  total_timesteps: 2048
  n_envs: 8
  n_steps: 32
  batch_size: 128
  n_epochs: 2
  value_warmup_steps: 512
  eval_every: 1024
  checkpoint_every: 1024
ppo_scratch_timesteps: 1024
bc_seeds: [0, 1]
