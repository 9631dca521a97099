# The paper's manipulation grid (Fetch pick-and-place with cube mass and friction): the paper's four
# methods, PEARL and a recurrent SAC x seeds 100-104 = 30 runs at the reference scale
# (the preset fetch).
#   ray job submit --address http://127.0.0.1:8265 --working-dir . -- \
#     sami-ray sweep --grid configs/sweeps/paper-fetch.yaml --address auto
grid:
  preset: [fetch]
  algo.method: [tesac, satesac, ccm, saccm, pearl, rnn_sac]
  algo.seed: [100, 101, 102, 103, 104]
set:
  runtime.device: cuda
resources:
  driver: {CPU: 1}
  replay: {CPU: 1}
  learner: {CPU: 1, GPU: 1}
  worker: {CPU: 1}
eval_episodes: 10
