# Every method side by side on the cheap Pendulum family: the paper's four, plain SAC and the baselines
# PEARL and a recurrent SAC, seeds 100-102, at the quickstart's budget (12,000 env steps), two trials at
# a time on 2 cores (results/methods_report/ was made with it):
#   sami-ray sweep --config configs/quickstart.yaml --grid configs/sweeps/methods-pendulum.yaml
#   sami-ray report runs/methods-pendulum --out report/
grid:
  algo.method: [sac, rnn_sac, pearl, tesac, ccm, satesac, saccm]
  algo.seed: [100, 101, 102]
set:
  log.progress: false
# Two trials side by side on 2 CPUs: each trial's 4 bundles add up to 1 CPU.
resources:
  driver: {CPU: 0.1}
  replay: {CPU: 0.1}
  learner: {CPU: 0.6}
  worker: {CPU: 0.2}
max_concurrent_trials: 2
eval_episodes: 10
