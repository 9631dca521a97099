# HumanoidStandup, pearl, reference scale
# Written by tools/make_suite_configs.py.
base: humanoidstandup.yaml
algo:
  method: pearl
