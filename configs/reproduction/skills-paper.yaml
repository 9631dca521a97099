# Claim (d) at the reference scale: SaCCM vs TESAC on Fetch push-or-pick, seeds 100-104 (10 runs).
#   sami-ray reproduce --claim skills --budget paper --address auto
grid:
  preset: [fetch]
  algo.method: [tesac, saccm]
  algo.seed: [100, 101, 102, 103, 104]
set:
  runtime.device: cuda
resources:
  driver: {CPU: 1}
  replay: {CPU: 1}
  learner: {CPU: 1, GPU: 1}
  worker: {CPU: 1}
eval_episodes: 0
