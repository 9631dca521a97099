# Walker (Walker2d-v5): every body_mass (and inertia) x mass, every dof_damping x damping. Episodes: 2000 steps.
# ASSUMPTION (row marked * in the spec): the value sets are HalfCheetah's.
family: Walker
splits:
  train:
    grid: {mass: [0.75, 0.85, 1.0, 1.15, 1.25], damping: [0.75, 0.85, 1.0, 1.15, 1.25]}
  moderate:
    grid: {mass: [0.4, 0.5, 1.5, 1.6], damping: [0.4, 0.5, 1.5, 1.6]}
  extreme:
    grid: {mass: [0.2, 0.3, 1.7, 1.8], damping: [0.2, 0.3, 1.7, 1.8]}
