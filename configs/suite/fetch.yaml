# Fetch: reference scale (6 training tasks)
# Written by tools/make_suite_configs.py.
env:
  family: Fetch
algo:
  total_env_steps: 4000000
  learning_starts: 12000
  train_every: 512
  gradient_steps: 16
contrast:
  k: 256
  weight_coef: 0.01
  window: 0
replay:
  capacity_per_task: 1000
  batch_mode: full
  batch_trajectories: 256
runtime:
  num_workers: 4
  envs_per_worker: 4
  device: auto
log:
  checkpoint_every: 100000
