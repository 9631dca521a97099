# Claim (c), small budget: SaTESAC vs CCM with K = 8 and K = 64 contrastive samples on Crippled
# HalfCheetah, seeds 100-102 (12 runs, the same runs as the generalisation claim's otherwise), two side
# by side on a 2-core machine: about 1 hour 15 minutes.
#   sami-ray reproduce --claim small-k --budget small
grid:
  preset: [crippledhalfcheetah-cpu]
  algo.method: [satesac, ccm]
  contrast.k: [8, 64]
  algo.seed: [100, 101, 102]
set:
  algo.total_env_steps: 100000
  runtime.learner_threads: 1
  log.checkpoint_every: 25000
resources:
  driver: {CPU: 0.2}
  replay: {CPU: 0.1}
  learner: {CPU: 0.4}
  worker: {CPU: 0.2}
max_concurrent_trials: 2
eval_episodes: 0
