# The task sets of MountainCarPower: a grid (one task per combination) or a list of tasks per split.
family: MountainCarPower
splits:
  train:
    grid: {power: [0.75, 1.0, 1.25], max_speed: [0.8, 1.2]}
  moderate:
    grid: {power: [0.5, 1.5]}
  extreme:
    grid: {power: [0.3, 2.0], max_speed: [0.6]}
