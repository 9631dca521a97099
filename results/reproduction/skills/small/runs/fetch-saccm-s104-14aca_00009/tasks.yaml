family: Fetch
splits:
  train:
    tasks:
    - friction: 0.1
      mass: 1.0
    - friction: 0.1
      mass: 5.0
    - friction: 0.1
      mass: 10.0
    - friction: 1.0
      mass: 1.0
    - friction: 5.0
      mass: 1.0
    - friction: 10.0
      mass: 1.0
  moderate:
    grid:
      friction:
      - 1.0
      - 5.0
      - 10.0
      mass:
      - 5.0
      - 10.0
  extreme:
    tasks:
    - friction: 0.1
      mass: 30.0
    - friction: 1.0
      mass: 30.0
    - friction: 5.0
      mass: 30.0
    - friction: 10.0
      mass: 30.0
    - friction: 30.0
      mass: 30.0
    - friction: 30.0
      mass: 1.0
    - friction: 30.0
      mass: 5.0
    - friction: 30.0
      mass: 10.0
