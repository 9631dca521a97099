# Claim (a), small budget: TESAC vs SaTESAC on Crippled HalfCheetah, seeds 100-104 (10 runs), on a
# 2-core machine, two runs side by side: about 1 hour in all. Each run trains 100,000 env steps over
# the 15 training tasks (6,667 per task; the reference trains 500,000 per task), with the reference's
# update schedule (16 updates every 128 env steps), task sets, losses and hyper-parameters, and the
# `-cpu` preset's networks (SAC 256x256, LSTM 64) and sequence-window batches.
#   sami-ray reproduce --claim generalisation --budget small
grid:
  preset: [crippledhalfcheetah-cpu]
  algo.method: [tesac, satesac]
  algo.seed: [100, 101, 102, 103, 104]
set:
  algo.total_env_steps: 100000
  runtime.learner_threads: 1
  log.checkpoint_every: 25000
# Two trials side by side on 2 CPUs: each trial's bundles add up to 0.9 CPU.
resources:
  driver: {CPU: 0.2}
  replay: {CPU: 0.1}
  learner: {CPU: 0.4}
  worker: {CPU: 0.2}
max_concurrent_trials: 2
eval_episodes: 0   # evaluated afterwards by `sami-ray eval` (`sami-ray reproduce`)
