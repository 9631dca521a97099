# SaTESAC on the family of mountain_car_family.py (this directory), sized like the package's
# configs/quickstart.yaml (12,000 env steps, then 10 evaluation episodes per task).
env:
  family: mountain_car_family:make_family
  eval_splits: [train, moderate, extreme]
algo: {method: satesac, total_env_steps: 12000, learning_starts: 1000, train_every: 16, gradient_steps: 16}
sac: {gamma: 0.99, hidden: [128, 128]}
encoder: {hidden: 32}
contrast: {k: 16, window: 32}
replay: {batch_trajectories: 16, window: 16, burn_in: 16}
runtime: {num_workers: 1, envs_per_worker: 4, chunk_steps: 200}
eval: {episodes: 10}
log: {name: mountaincar-satesac}
