# Claim (d), small budget: SaCCM vs TESAC on Fetch push-or-pick (cube mass x table friction), seeds
# 100-104 (10 runs of 100,000 env steps; the `-cpu` preset), two side by side on a 2-core machine:
# measured 37.5 minutes on a quiet fast host, evaluations included (docs/results.md).
#   sami-ray reproduce --claim skills --budget small
grid:
  preset: [fetch-cpu]
  algo.method: [tesac, saccm]
  algo.seed: [100, 101, 102, 103, 104]
set:
  runtime.learner_threads: 1
  log.checkpoint_every: 25000
resources:
  driver: {CPU: 0.2}
  replay: {CPU: 0.1}
  learner: {CPU: 0.4}
  worker: {CPU: 0.2}
max_concurrent_trials: 2
eval_episodes: 0
