# CrippledWalker, pearl, reference scale
# Written by tools/make_suite_configs.py.
base: crippledwalker.yaml
algo:
  method: pearl
