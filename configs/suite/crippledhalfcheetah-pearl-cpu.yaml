# CrippledHalfCheetah, pearl, 2-core machine
# Written by tools/make_suite_configs.py.
base: crippledhalfcheetah-cpu.yaml
algo:
  method: pearl
