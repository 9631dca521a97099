# Claim (a) at the reference scale: TESAC, SaTESAC, CCM and SaCCM, with the baselines PEARL and a
# recurrent SAC, on Crippled HalfCheetah and HalfCheetah, seeds 100-104 (60 runs of 500,000 env steps
# per task; the preset <family>).
# For a cluster with one GPU per trial's learner (README "Sweeps, searches and clusters"):
#   sami-ray reproduce --claim generalisation --budget paper --address auto
grid:
  preset: [crippledhalfcheetah, halfcheetah]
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
