# SlimHumanoid, pearl, reference scale
# Written by tools/make_suite_configs.py.
base: slimhumanoid.yaml
algo:
  method: pearl
