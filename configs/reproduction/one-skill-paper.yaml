# Claim (b) at the reference scale: the four methods, PEARL and a recurrent SAC on Hopper, seeds
# 100-104 (30 runs).
#   sami-ray reproduce --claim one-skill --budget paper --address auto
grid:
  preset: [hopper]
  algo.method: [tesac, satesac, ccm, saccm, pearl, rnn_sac]
  algo.seed: [100, 101, 102, 103, 104]
set:
  runtime.device: cuda
resources:
  driver: {CPU: 1}
  replay: {CPU: 1}
  learner: {CPU: 1, GPU: 1}
  worker: {CPU: 1}
eval_episodes: 0
