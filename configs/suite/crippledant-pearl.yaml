# CrippledAnt, pearl, reference scale
# Written by tools/make_suite_configs.py.
base: crippledant.yaml
algo:
  method: pearl
