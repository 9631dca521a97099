# Crippled Hopper-v5 (1000-step episodes). cripple: actuator indices (0 thigh, 1 leg, 2 foot) masked to 0,
# their geoms coloured red. The spec gives no moderate split for this family ("—"), so there is none.
family: CrippledHopper
splits:
  # Nothing crippled.
  train:
    grid: {cripple: [[]]}
  extreme:
    grid: {cripple: [[0], [1], [2]]}
