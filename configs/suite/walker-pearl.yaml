# Walker, pearl, reference scale
# Written by tools/make_suite_configs.py.
base: walker.yaml
algo:
  method: pearl
