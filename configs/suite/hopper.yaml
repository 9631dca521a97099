# Hopper: reference scale (25 training tasks)
# Written by tools/make_suite_configs.py.
env:
  family: Hopper
algo:
  total_env_steps: 12500000
  learning_starts: 50000
  train_every: 3200
  gradient_steps: 16
encoder:
  key_projection: false
contrast:
  k: 16
  weight_coef: 0.1
  window: 0
replay:
  capacity_per_task: 100
  batch_mode: full
  batch_trajectories: 16
runtime:
  num_workers: 4
  envs_per_worker: 4
  device: auto
log:
  checkpoint_every: 100000
