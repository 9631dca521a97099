# CrippledHopper: reference scale (1 training tasks). total_env_steps 500,000 over all 1 training
# tasks = 500,000 per task. The reference code trains 500k steps per task (x 1 = 500,000). The paper
# reports 1.6M steps per environment (algo.total_env_steps=1600000). Updates: 16 every 128 env steps
# (= every 128 steps per task).
# Written by tools/make_suite_configs.py.
env:
  family: CrippledHopper
  eval_splits:
  - train
  - extreme
algo:
  total_env_steps: 500000
  learning_starts: 2000
  train_every: 128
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
