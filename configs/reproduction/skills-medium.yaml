# Claim (d), medium budget: SaCCM vs TESAC on Fetch push-or-pick (cube mass x table friction),
# seeds 100-104 (10 runs) of 400,000 env steps each: a quarter of the paper's per-environment budget,
# the reference schedule, task sets and losses, the `-cpu` preset's networks. Checkpoints at 100k,
# 200k, 300k and 400k env steps are kept; `sami-ray reproduce` evaluates 100k and 200k with 20
# episodes per task and 400k with the protocol's 100, and reports the gap at each (the trend).
#   sami-ray reproduce --claim skills --budget medium --commit
grid:
  preset: [fetch-cpu]
  algo.method: [tesac, saccm]
  algo.seed: [100, 101, 102, 103, 104]
set: {algo.total_env_steps: 400000, runtime.learner_threads: 1, log.checkpoint_every: 100000,
  log.keep_checkpoints: 4}
resources:
  driver: {CPU: 0.2}
  replay: {CPU: 0.1}
  learner: {CPU: 0.4}
  worker: {CPU: 0.2}
max_concurrent_trials: 2
eval_episodes: 0
