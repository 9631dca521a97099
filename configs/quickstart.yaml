# Quickstart: SaTESAC on randomized Pendulum (pole mass x length), CPU-sized. ~5 min on 2 cores.
env:
  family: Pendulum
algo:
  method: satesac
  total_env_steps: 12000
  learning_starts: 1000
  train_every: 16
  gradient_steps: 16
sac:
  gamma: 0.99
  hidden: [128, 128]
encoder:
  hidden: 32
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
  chunk_steps: 200
eval:
  episodes: 10   # the paper's protocol is 100 per task (`sami-ray eval` later); 10 keeps this ~5 min
log:
  name: ""
