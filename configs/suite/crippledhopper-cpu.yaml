# CrippledHopper: sized for a 2-core machine. total_env_steps 200,000 over all 1 training tasks =
# 200,000 per task. The reference code trains 500k steps per task (x 1 = 500,000). The paper reports
# 1.6M steps per environment (algo.total_env_steps=1600000). Updates: 16 every 128 env steps (= every
# 128 steps per task).
# Written by tools/make_suite_configs.py.
base: crippledhopper.yaml
algo:
  total_env_steps: 200000
  learning_starts: 5000
  train_every: 128
  gradient_steps: 16
sac:
  hidden:
  - 256
  - 256
encoder:
  hidden: 64
contrast:
  k: 16
  window: 32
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
