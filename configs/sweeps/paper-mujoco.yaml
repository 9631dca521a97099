# The paper's MuJoCo grid: 10 task families x 6 methods (the paper's four, PEARL and a recurrent SAC)
# x seeds 100-104 = 300 runs at the reference scale (the preset <family>). Submit it to a
# cluster (README "Sweeps, searches and clusters"):
#   ray job submit --address http://127.0.0.1:8265 --working-dir . -- \
#     sami-ray sweep --grid configs/sweeps/paper-mujoco.yaml --address auto
grid:
  preset:
    - halfcheetah
    - hopper
    - walker
    - ant
    - slimhumanoid
    - humanoidstandup
    - crippledhalfcheetah
    - crippledwalker
    - crippledant
    - crippledhopper
  algo.method: [tesac, satesac, ccm, saccm, pearl, rnn_sac]
  algo.seed: [100, 101, 102, 103, 104]
set:
  runtime.device: cuda
# One trial: its driver, the replay, a GPU learner and runtime.num_workers (4) rollout workers.
resources:
  driver: {CPU: 1}
  replay: {CPU: 1}
  learner: {CPU: 1, GPU: 1}
  worker: {CPU: 1}
eval_episodes: 10
