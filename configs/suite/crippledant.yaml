# CrippledAnt: reference scale (3 training tasks)
# Written by tools/make_suite_configs.py.
env:
  family: CrippledAnt
algo:
  total_env_steps: 1500000
  learning_starts: 6000
  train_every: 384
  gradient_steps: 16
encoder:
  key_projection: true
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
