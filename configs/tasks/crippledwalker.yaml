# Crippled Walker2d-v5 (2000-step episodes). cripple: actuator indices masked to 0 (0 thigh, 1 leg,
# 2 foot = right leg; 3 thigh_left, 4 leg_left, 5 foot_left = left leg); crippled geoms are coloured
# red and shrunk to half size.
family: CrippledWalker
splits:
  # One right-leg joint crippled.
  train:
    grid: {cripple: [[0], [1], [2]]}
  # One left-leg joint crippled.
  moderate:
    grid: {cripple: [[3], [4], [5]]}
  # The whole left leg.
  extreme:
    grid: {cripple: [[3, 4, 5]]}
