# Claim (b), small budget: TESAC vs SaTESAC on Hopper, seeds 100-104 (10 runs of 100,000 env steps
# over the 25 training tasks; `-cpu` networks, the reference schedule), two side by side on a 2-core
# machine. The claim is that a Sa-method loses nothing where one skill suffices: one pair asks it; the
# paper budget runs all four methods. Measured on a slow day of a 2-core host (docs/results.md): a run
# trained in 12.5-29.5 minutes beside another; its evaluation (10 episodes of 2,000 steps on each of
# 25 + 16 + 6 tasks) took 36 minutes, the larger cost: several hours in all on 2 cores.
#   python tools/reproduce.py --claim one-skill --budget small
grid:
  base: [configs/suite/hopper-cpu.yaml]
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
