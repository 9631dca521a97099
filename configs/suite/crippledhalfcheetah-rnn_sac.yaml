# CrippledHalfCheetah, rnn_sac, reference scale
# Written by tools/make_suite_configs.py.
base: crippledhalfcheetah.yaml
algo:
  method: rnn_sac
