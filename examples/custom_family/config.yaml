# Trains SaTESAC on the family of mountain_car_family.py (this directory): a few minutes on 2 cores.
env:
  family: mountain_car_family:make_family
  eval_splits: [train, moderate, extreme]
algo: {method: satesac, total_env_steps: 12000, learning_starts: 2000, train_every: 100, gradient_steps: 100}
sac: {hidden: [64, 64]}
encoder: {hidden: 32, context_dim: 4}
contrast: {k: 8}
replay: {batch_trajectories: 16, window: 32, burn_in: 16}
runtime: {envs_per_worker: 4}
eval: {episodes: 10}
log: {name: mountaincar-satesac}
