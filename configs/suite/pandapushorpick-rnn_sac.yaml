# PandaPushOrPick, rnn_sac, reference scale
# Written by tools/make_suite_configs.py.
base: pandapushorpick.yaml
algo:
  method: rnn_sac
