# CrippledHopper, pearl, reference scale
# Written by tools/make_suite_configs.py.
base: crippledhopper.yaml
algo:
  method: pearl
