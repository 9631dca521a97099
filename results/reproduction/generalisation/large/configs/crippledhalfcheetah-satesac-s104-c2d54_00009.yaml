env:
  family: CrippledHalfCheetah
  train_split: train
  eval_splits:
  - train
  - moderate
  - extreme
  max_episode_steps: 0
  expose_context: false
  early_termination: reference
  crash_probability: 0.0
  crash_workers: []
algo:
  method: satesac
  seed: 104
  total_env_steps: 1600000
  learning_starts: 5000
  train_every: 128
  gradient_steps: 16
sac:
  gamma: 0.95
  tau: 0.05
  lr: 0.001
  hidden:
  - 256
  - 256
  init_alpha: 1.0
  target_entropy_scale: 1.0
encoder:
  hidden: 64
  context_dim: 6
  momentum_tau: 0.05
  lr: 0.001
  key_projection: false
contrast:
  sampler: auto
  form: nce
  k: 16
  negative_ratio: 0.5
  temperature: 0.1
  weight_coef: 0.1
  weight_rule: auto
  window: 32
pearl:
  latent_dim: 5
  hidden:
  - 200
  - 200
  - 200
  kl_lambda: 0.1
replay:
  capacity_per_task: 100
  capacity_bytes: 4294967296
  batch_mode: window
  batch_trajectories: 16
  window: 16
  burn_in: 16
  state_stride: 16
  durable: true
  fsync: false
  snapshot_every: 0
runtime:
  backend: ray
  address: ''
  num_cpus: 0
  num_workers: 1
  envs_per_worker: 4
  chunk_steps: 400
  max_policy_lag: 0
  max_inflight_inserts: 4
  max_actor_restarts: -1
  max_consecutive_skips: 100
  learner_threads: 1
  device: cpu
  learner_resources: []
  learner_precision: fp32
eval:
  episodes: 100
  workers: 0
  width: 16
log:
  root: /work/main/runs/reproduction/generalisation-large/trials
  storage: ''
  name: crippledhalfcheetah-satesac-s104-c2d54_00009
  log_every_s: 10.0
  checkpoint_every: 100000
  keep_checkpoints: 16
  progress: false
