family: CrippledHalfCheetah
splits:
  train:
    grid:
      cripple:
      - - 3
      - - 4
      - - 5
      mass:
      - 0.75
      - 0.85
      - 1.0
      - 1.15
      - 1.25
  moderate:
    grid:
      cripple:
      - - 0
      - - 1
      - - 2
  extreme:
    grid:
      cripple:
      - - 0
        - 3
      - - 0
        - 4
      - - 0
        - 5
      - - 1
        - 3
      - - 1
        - 4
      - - 1
        - 5
      - - 2
        - 3
      - - 2
        - 4
      - - 2
        - 5
