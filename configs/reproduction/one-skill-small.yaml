# Claim (b), small budget: TESAC, SaTESAC, CCM and SaCCM on Hopper, seeds 100-104 (20 runs of 100,000
# env steps over the 25 training tasks; `-cpu` networks, the reference schedule), two side by side on a
# 2-core machine: about 2 hours.
#   python tools/reproduce.py --claim one-skill --budget small
grid:
  base: [configs/suite/hopper-cpu.yaml]
  algo.method: [tesac, satesac, ccm, saccm]
  algo.seed: [100, 101, 102, 103, 104]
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
