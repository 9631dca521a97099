# CrippledAnt, rnn_sac, 2-core machine
# Written by tools/make_suite_configs.py.
base: crippledant-cpu.yaml
algo:
  method: rnn_sac
