# HalfCheetah, rnn_sac, reference scale
# Written by tools/make_suite_configs.py.
base: halfcheetah.yaml
algo:
  method: rnn_sac
