# Claim (b), small budget: TESAC vs SaTESAC on Hopper, seeds 100-104 (10 runs of 100,000 env steps
# over the 25 training tasks; `-cpu` networks, the reference schedule), two side by side on a 2-core
# machine. The claim is that a Sa-method loses nothing where one skill suffices: one pair asks it; the
# paper budget runs all four methods. Measured on a quiet fast 2-core host (docs/results.md): 27 minutes
# for the ten runs; a run trained in 3-6 minutes beside another, and its evaluation (10 episodes of
# 2,000 steps on each of 25 + 16 + 6 tasks, in lockstep) took about 1.5.
#   sami-ray reproduce --claim one-skill --budget small
grid:
  preset: [hopper-cpu]
  algo.method: [tesac, satesac]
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
