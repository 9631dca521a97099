# PandaPushOrPick, ccm, 2-core machine
# Written by tools/make_suite_configs.py.
base: pandapushorpick-cpu.yaml
algo:
  method: ccm
