# The contrastive hyper-parameters of SaTESAC/SaCCM: loss weight coefficient, temperature, batch K.
#   sami-ray tune --preset halfcheetah-satesac-cpu --search configs/search/contrastive.yaml
# ASHA stops the weaker half of the trials at every rung (a rung counts reported checkpoints:
# here one per 20k env steps of a 200k-step run). The final zero-shot evaluation per split of every
# trial is in index.parquet (eval_<split>).
space:
  contrast.weight_coef: {loguniform: [0.01, 1.0]}
  contrast.temperature: {loguniform: [0.03, 1.0]}
  contrast.k: {choice: [8, 16, 32]}
metric: return_recent   # training return over the last 20 episodes, reported with every checkpoint
mode: max
num_samples: 16
scheduler: {type: asha, max_t: 10, grace_period: 2, reduction_factor: 2}
set:
  algo.total_env_steps: 200000
  log.checkpoint_every: 20000
# a searcher that learns from finished trials (pip install ".[tune]"):
# searcher: optuna
