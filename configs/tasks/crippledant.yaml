# Crippled Ant-v5 (2000-step episodes). cripple: list of LEG indices (as in the reference's crippled Ant):
# leg 0 front-left (actuators hip_1, ankle_1), 1 front-right, 2 back, 3 right-back (hip_4, ankle_4).
# A crippled leg's actions are masked to 0 and its geoms are coloured red and shrunk to half size.
family: CrippledAnt
splits:
  train:
    grid: {cripple: [[0], [1], [2]]}
  moderate:
    grid: {cripple: [[3]]}
  # ASSUMPTION: "2 legs" read as every pair of the four legs (6 tasks).
  extreme:
    grid: {cripple: [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]}
