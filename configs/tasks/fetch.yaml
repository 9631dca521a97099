# Fetch pick-and-place, goal on the table (50-step episodes, success < 0.05 m ends the episode).
# friction f: sliding friction coefficient set on BOTH the cube geom and the table geom (MuJoCo uses
#   the max of the two geoms in contact); pristine value 1.0 on both.
# mass m: the cube's ABSOLUTE mass in kg (inertia scaled alike), not a scale of the pristine 2.0 kg.
#   Why: the spec's m comes from Panda-gym, whose cube is 1 kg by default, so m = 1 is the default
#   cube of the reference and m = 30 is 30x heavier; absolute kg keeps those ratios and the train
#   centre at the reference's default cube.
# Grid f in {0.1,1,5,10,30} x m in {1,5,10,30}; each task is one (f, m) cell.
family: Fetch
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
