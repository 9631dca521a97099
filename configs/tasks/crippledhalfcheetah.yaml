# Crippled HalfCheetah-v5 (1000-step episodes). cripple: list of actuator indices whose action is
# masked to 0 (0 bthigh, 1 bshin, 2 bfoot = back leg; 3 fthigh, 4 fshin, 5 ffoot = front leg); their
# geoms are coloured red.
family: CrippledHalfCheetah
splits:
  # One front joint crippled, combined with the HalfCheetah mass train set (15 tasks).
  train:
    grid: {cripple: [[3], [4], [5]], mass: [0.75, 0.85, 1.0, 1.15, 1.25]}
  # ASSUMPTION: the test splits keep mass at its default 1.0 (the spec names the mass set for train only).
  moderate:
    grid: {cripple: [[0], [1], [2]]}
  # Two joints, one per leg: every (back, front) pair (9 tasks).
  extreme:
    grid: {cripple: [[0, 3], [0, 4], [0, 5], [1, 3], [1, 4], [1, 5], [2, 3], [2, 4], [2, 5]]}
