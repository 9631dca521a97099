# Ant-v5, per-leg scheme of the reference (CaDM): bodies of legs 1-2 (front-left, front-right) have
# mass/inertia x s and legs 3-4 (back, right-back) x 1/s; the torso is unchanged. The same per-leg
# scheme applies to the leg joints' dof_damping. Episodes: 2000 steps.
family: Ant
splits:
  train:
    grid: {mass: [0.75, 0.85, 1.0, 1.15, 1.25], damping: [0.75, 0.85, 1.0, 1.15, 1.25]}
  # Test splits vary mass only; damping stays at its default 1.0.
  moderate:
    grid: {mass: [0.4, 0.5, 1.5, 1.6]}
  # ASSUMPTION: the spec writes the extreme set as {0.2,...,0.6}; read here as steps of 0.1.
  extreme:
    grid: {mass: [0.2, 0.3, 0.4, 0.5, 0.6]}
