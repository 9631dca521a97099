# Ant, rnn_sac, reference scale
# Written by tools/make_suite_configs.py.
base: ant.yaml
algo:
  method: rnn_sac
