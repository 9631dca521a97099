# Hopper-v5: every body_mass (and inertia) x mass, every dof_damping x damping. Episodes: 2000 steps.
family: Hopper
splits:
  train:
    grid: {mass: [0.5, 0.75, 1.0, 1.25, 1.5], damping: [0.5, 0.75, 1.0, 1.25, 1.5]}
  moderate:
    grid: {mass: [0.25, 0.375, 1.75, 2.0], damping: [0.25, 0.375, 1.75, 2.0]}
  # {0.25, 1.75}^2 plus mass 4.0. ASSUMPTION (marked * in the spec): mass 4.0 is combined with the
  # same damping values, i.e. mass {0.25, 1.75, 4.0} x damping {0.25, 1.75} (6 tasks).
  extreme:
    grid: {mass: [0.25, 1.75, 4.0], damping: [0.25, 1.75]}
