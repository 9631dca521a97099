# SaTESAC on randomized HalfCheetah at the reference scale and schedule (the preset halfcheetah:
# MLP 512x3, LSTM 128, 16 whole episodes per RL batch, 16 gradient steps every 128 env steps per task =
# every 3200 env steps over the 25 training tasks, learning after 2000 steps per task, contrastive pairs
# over every step of the trajectories). The budget here is the paper's 1.6M env steps; the reference
# code runs 500k per task (12.5M, the preset's total). A GPU learner is advised.
preset: halfcheetah-satesac
algo:
  total_env_steps: 1600000
log:
  checkpoint_every: 50000
