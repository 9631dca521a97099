# PandaPushOrPick: sized for a 2-core machine. total_env_steps 100,000 over all 6 training tasks =
# 16,666 per task. The paper reports 1.6M steps per environment (algo.total_env_steps=1600000).
# Updates: 16 every 64 env steps (= every 10.67 steps per task).
# Written by tools/make_suite_configs.py.
base: pandapushorpick.yaml
algo:
  total_env_steps: 100000
  learning_starts: 5000
  train_every: 64
  gradient_steps: 16
sac:
  hidden:
  - 256
  - 256
encoder:
  hidden: 64
contrast:
  k: 16
  window: 0
replay:
  batch_mode: window
  batch_trajectories: 16
  window: 16
  burn_in: 16
  capacity_per_task: 100
runtime:
  num_workers: 1
  envs_per_worker: 4
  chunk_steps: 400
  device: cpu
log:
  checkpoint_every: 20000
