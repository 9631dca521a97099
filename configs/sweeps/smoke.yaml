# Two tiny trials on the cheap Pendulum family, sized for 2 cores (a minute or two):
#   sami-ray sweep --config configs/quickstart.yaml --grid configs/sweeps/smoke.yaml
grid:
  algo.seed: [100, 101]
set:
  algo.total_env_steps: 600
  algo.learning_starts: 200
  algo.train_every: 100
  algo.gradient_steps: 2
  env.eval_splits: [train, extreme]
  sac.hidden: [16, 16]
  encoder.hidden: 8
  contrast.k: 4
  contrast.window: 16
  replay.batch_trajectories: 4
  runtime.envs_per_worker: 2
  runtime.chunk_steps: 200
  log.checkpoint_every: 200
# Both trials side by side on 2 CPUs: each trial's 4 bundles add up to 0.8 CPU.
resources:
  driver: {CPU: 0.2}
  replay: {CPU: 0.1}
  learner: {CPU: 0.3}
  worker: {CPU: 0.2}
max_concurrent_trials: 2
eval_episodes: 1
