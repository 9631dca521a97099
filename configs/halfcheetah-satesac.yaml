# SaTESAC on randomized HalfCheetah at the reference scale (spec defaults: MLP 512x3, LSTM 128,
# 16 whole episodes per RL batch, 16 gradient steps every 128 env steps). A GPU learner is advised.
env:
  family: HalfCheetah
algo:
  method: satesac
  total_env_steps: 1600000
  learning_starts: 50000    # 2000 steps per task x 25 tasks
replay:
  batch_mode: full
runtime:
  num_workers: 4
  envs_per_worker: 4
  device: auto
log:
  checkpoint_every: 50000
