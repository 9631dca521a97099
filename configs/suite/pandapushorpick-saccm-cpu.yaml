# PandaPushOrPick, saccm, 2-core machine
# Written by tools/make_suite_configs.py.
base: pandapushorpick-cpu.yaml
algo:
  method: saccm
