# Hopper, pearl, reference scale
# Written by tools/make_suite_configs.py.
base: hopper.yaml
algo:
  method: pearl
