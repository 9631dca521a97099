# SaTESAC on randomized HalfCheetah (25 training tasks), sized for a 2-core machine:
# 256x256 MLPs, LSTM 64, sequence windows instead of whole 1000-step episodes. Not the reference schedule:
# 200k env steps over all tasks (8k per task; the reference code runs 500k per task, the paper 1.6M per
# environment) with 16 updates every 64 env steps (50x the reference's update-to-data ratio), so that a
# short CPU run learns something; configs/halfcheetah-satesac.yaml is the reference scale.
env:
  family: HalfCheetah
algo:
  method: satesac
  total_env_steps: 200000
  learning_starts: 5000
  train_every: 64
  gradient_steps: 16
sac:
  hidden: [256, 256]
encoder:
  hidden: 64
contrast:
  k: 16
  window: 32
replay:
  batch_trajectories: 16
  window: 16
  burn_in: 16
runtime:
  num_workers: 1
  envs_per_worker: 4
  chunk_steps: 400
log:
  checkpoint_every: 20000
