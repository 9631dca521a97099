# Fetch, pearl, reference scale
# Written by tools/make_suite_configs.py.
base: fetch.yaml
algo:
  method: pearl
