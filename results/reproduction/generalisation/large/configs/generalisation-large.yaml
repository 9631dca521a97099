grid:
  preset:
  - crippledhalfcheetah-cpu
  algo.method:
  - tesac
  - satesac
  algo.seed:
  - 100
  - 101
  - 102
  - 103
  - 104
set:
  algo.total_env_steps: 1600000
  runtime.learner_threads: 1
  log.checkpoint_every: 100000
  log.keep_checkpoints: 16
resources:
  driver:
    CPU: 0.2
  replay:
    CPU: 0.1
  learner:
    CPU: 0.4
  worker:
    CPU: 0.2
max_concurrent_trials: 2
eval_episodes: 0
