# Claim (a), large budget: TESAC vs SaTESAC on Crippled HalfCheetah, seeds 100-104 (10 runs) of
# 1,600,000 env steps each: the paper's per-environment budget, with the reference schedule, task sets and
# losses, and the `-cpu` preset's networks (the paper's are larger: the `paper` budget keeps them, for a
# GPU cluster). Every 100k env steps a checkpoint is kept (16 a run, about 4 MB each); `sami-ray reproduce`
# evaluates 100k, 200k, 400k and 800k with 20 episodes per task and 1.6M with the protocol's 100, and the
# report leads with the gap's trend over those five checkpoints. Two runs train side by side (a pair of
# seeds); a sitting that stops is continued by the same command, reusing the committed runs.
#   sami-ray reproduce --claim generalisation --budget large --commit
grid:
  preset: [crippledhalfcheetah-cpu]
  algo.method: [tesac, satesac]
  algo.seed: [100, 101, 102, 103, 104]
set: {algo.total_env_steps: 1600000, runtime.learner_threads: 1, log.checkpoint_every: 100000,
  log.keep_checkpoints: 16}
resources:
  driver: {CPU: 0.2}
  replay: {CPU: 0.1}
  learner: {CPU: 0.4}
  worker: {CPU: 0.2}
max_concurrent_trials: 2
eval_episodes: 0
