# SlimHumanoid: Humanoid-v5 with the 45-d observation (no cinert/cvel/qfrc_actuator/cfrc_ext).
# Every body_mass (and inertia) x mass, every dof_damping x damping. Episodes: 1000 steps.
family: SlimHumanoid
splits:
  train:
    grid: {mass: [0.8, 0.9, 1.0, 1.15, 1.25], damping: [0.8, 0.9, 1.0, 1.15, 1.25]}
  moderate:
    grid: {mass: [0.6, 0.7, 1.5, 1.6], damping: [0.6, 0.7, 1.5, 1.6]}
  extreme:
    grid: {mass: [0.4, 0.5, 1.7, 1.8], damping: [0.4, 0.5, 1.7, 1.8]}
