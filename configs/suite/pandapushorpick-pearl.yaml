# PandaPushOrPick, pearl, reference scale
# Written by tools/make_suite_configs.py.
base: pandapushorpick.yaml
algo:
  method: pearl
