# CrippledAnt, rnn_sac, reference scale
# Written by tools/make_suite_configs.py.
base: crippledant.yaml
algo:
  method: rnn_sac
