family: Hopper
splits:
  train:
    grid:
      mass:
      - 0.5
      - 0.75
      - 1.0
      - 1.25
      - 1.5
      damping:
      - 0.5
      - 0.75
      - 1.0
      - 1.25
      - 1.5
  moderate:
    grid:
      mass:
      - 0.25
      - 0.375
      - 1.75
      - 2.0
      damping:
      - 0.25
      - 0.375
      - 1.75
      - 2.0
  extreme:
    grid:
      mass:
      - 0.25
      - 1.75
      - 4.0
      damping:
      - 0.25
      - 1.75
