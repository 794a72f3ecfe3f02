# Three robots, for the launcher test that kills two of them in the same instant (tests/test_launcher.py): only
# tiago can grasp the two objects (`hrteam scores`: pr2 and baxter score 0), so it does the whole task alone while
# pr2 and baxter stand by, and the run can go on without them.
name: three-robots-small
world:
  table_top: 0.625
  goal_tolerance: 0.05
objects:
  cup:    {shape: cylinder, size: [0.060, 0.060, 0.090], mass: 0.20, start: [ 0.34, -0.10], goal: [ 0.34,  0.12], color: [0.9, 0.9, 0.95, 1]}
  sugar:  {shape: cylinder, size: [0.055, 0.055, 0.080], mass: 0.15, start: [ 0.24,  0.02], goal: [ 0.24, -0.16], color: [0.95, 0.95, 0.8, 1]}
teammates:
  - {name: pr2,    model: panda, base: [-0.45, -0.62,  90.0], gripper: {orientation: sideways, max_opening: 0.065}}
  - {name: baxter, model: panda, base: [-0.45,  0.55, -90.0], gripper: {orientation: top-down, max_opening: 0.080}}
  - {name: tiago,  model: panda, base: [ 0.62,  0.0,  180.0], gripper: {orientation: top-down, max_opening: 0.080}}
metric:
  w_distance: 1.0
  w_grasp: 0.02
  mode: distance-and-grasp
task:
  type: THEN
  name: serve
  children:
    - {type: PLACE, object: cup}
    - {type: PLACE, object: sugar}
