# PandaPushOrPick: reference scale (6 training tasks). total_env_steps 4,000,000 over all 6 training
# tasks = 666,666 per task. The paper reports 1.6M steps per environment
# (algo.total_env_steps=1600000). Updates: 16 every 512 env steps (= every 85.33 steps per task).
# Written by tools/make_suite_configs.py.
env:
  family: PandaPushOrPick
  eval_splits:
  - train
  - moderate
  - extreme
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
