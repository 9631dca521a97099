# Cheap family for tests and the quickstart (as CaDM used): Pendulum-v1 pole mass and length scaled.
family: Pendulum
splits:
  train:
    grid: {mass: [0.8, 1.0, 1.2], length: [0.8, 1.0, 1.2]}
  moderate:
    grid: {mass: [0.6, 1.4], length: [0.6, 1.4]}
  extreme:
    grid: {mass: [0.5, 1.5], length: [0.5, 1.5]}
