# Panda push-or-pick (panda-gym 3.0.7 on PyBullet; the paper's manipulation benchmark): pick-and-place
# with the goal on the table and a free gripper, 50-step episodes, success < 0.05 m ends the episode.
# Needs the panda extra: pip install -e ".[panda]".
# friction f: the TABLE's lateral friction (PyBullet multiplies the two bodies' coefficients; the cube's
#   stays at its 1.0), as the authors' modified environment (uoe-agents/Skill-aware-Panda-gym) sets it.
# mass m: the cube's absolute mass in kg (inertia scaled alike); panda-gym's cube is 1 kg.
# Grid f in {0.1,1,5,10,30} x m in {1,5,10,30}; each task is one (f, m) cell (the paper's task sets).
family: PandaPushOrPick
splits:
  # (f=0.1, m in {1,5,10}) and (f in {1,5,10}, m=1): 6 tasks.
  train:
    tasks:
      - {friction: 0.1, mass: 1.0}
      - {friction: 0.1, mass: 5.0}
      - {friction: 0.1, mass: 10.0}
      - {friction: 1.0, mass: 1.0}
      - {friction: 5.0, mass: 1.0}
      - {friction: 10.0, mass: 1.0}
  # f in {1,5,10} x m in {5,10}: 6 tasks.
  moderate:
    grid: {friction: [1.0, 5.0, 10.0], mass: [5.0, 10.0]}
  # m = 30 (any f) and f = 30 (any m): 5 + 4 - 1 = 8 tasks.
  extreme:
    tasks:
      - {friction: 0.1, mass: 30.0}
      - {friction: 1.0, mass: 30.0}
      - {friction: 5.0, mass: 30.0}
      - {friction: 10.0, mass: 30.0}
      - {friction: 30.0, mass: 30.0}
      - {friction: 30.0, mass: 1.0}
      - {friction: 30.0, mass: 5.0}
      - {friction: 30.0, mass: 10.0}
