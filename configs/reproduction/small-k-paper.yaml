# Claim (c) at the reference scale: SaTESAC vs CCM with K in {8, 16, 64} on Crippled HalfCheetah,
# seeds 100-104 (30 runs).
#   sami-ray reproduce --claim small-k --budget paper --address auto
grid:
  preset: [crippledhalfcheetah]
  algo.method: [satesac, ccm]
  contrast.k: [8, 16, 64]
  algo.seed: [100, 101, 102, 103, 104]
set:
  runtime.device: cuda
resources:
  driver: {CPU: 1}
  replay: {CPU: 1}
  learner: {CPU: 1, GPU: 1}
  worker: {CPU: 1}
eval_episodes: 0
