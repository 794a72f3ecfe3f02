# A tall bottle set down on the edge of a tray topples at start and lies on its side (deterministic in pybullet):
# an arm that can stand it up picks it lying and sets it down standing at its goal (tests/test_feasibility_e2e.py).
name: tipped-at-start
world:
  table_top: 0.625
  goal_tolerance: 0.05
objects:
  cup:    {shape: cylinder, size: [0.060, 0.060, 0.090], mass: 0.20, start: [-0.12, -0.03], goal: [-0.30, 0.14], color: [0.9, 0.9, 0.95, 1]}
  tray:   {shape: box,      size: [0.200, 0.200, 0.060], mass: 0.50, start: [ 0.20, -0.10], goal: [ 0.20, -0.10], color: [0.5, 0.5, 0.5, 1]}
  bottle: {shape: cylinder, size: [0.040, 0.040, 0.350], mass: 0.10, start: [ 0.283, -0.10], goal: [ 0.30, 0.15], color: [0.2, 0.6, 0.2, 1]}
teammates:
  - {name: pr2,    model: panda, base: [0.0, -0.62,  90.0], gripper: {orientation: sideways, max_opening: 0.065}}
  - {name: baxter, model: panda, base: [0.0,  0.55, -90.0], gripper: {orientation: top-down, max_opening: 0.080}}
metric:
  mode: distance
task:
  type: AND
  name: serve
  children:
    - {type: PLACE, object: cup}
    - {type: PLACE, object: bottle}
