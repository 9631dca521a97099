# CrippledWalker: reference scale (3 training tasks). total_env_steps 1,500,000 over all 3 training
# tasks = 500,000 per task. The reference code trains 500k steps per task (x 3 = 1,500,000). The paper
# reports 1.6M steps per environment (algo.total_env_steps=1600000). Updates: 16 every 384 env steps
# (= every 128 steps per task).
# Written by tools/make_suite_configs.py.
env:
  family: CrippledWalker
  eval_splits:
  - train
  - moderate
  - extreme
algo:
  total_env_steps: 1500000
  learning_starts: 6000
  train_every: 384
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
