# Two robots with the grasp score; pr2's jaws (6.5 cm) cannot hold the 7 cm apple, so the apple is baxter's alone:
# with baxter killed the team cannot complete, and pr2 says so within seconds (tests/test_feasibility_e2e.py).
name: baxter-alone-grasps-the-apple
world:
  table_top: 0.625
  goal_tolerance: 0.05
objects:
  cup:    {shape: cylinder, size: [0.060, 0.060, 0.090], mass: 0.20, start: [-0.12, -0.03], goal: [ 0.30,  0.14], color: [0.9, 0.9, 0.95, 1]}
  apple:  {shape: sphere,   size: [0.070, 0.070, 0.070], mass: 0.15, start: [-0.03,  0.08], goal: [ 0.42,  0.06], color: [0.8, 0.1, 0.1, 1]}
teammates:
  - {name: pr2,    model: panda, base: [0.0, -0.62,  90.0], gripper: {orientation: sideways, max_opening: 0.065}}
  - {name: baxter, model: panda, base: [0.0,  0.55, -90.0], gripper: {orientation: top-down, max_opening: 0.080}}
metric:
  w_distance: 1.0
  w_grasp: 0.02
  mode: distance-and-grasp
task:
  type: AND
  name: serve
  children:
    - {type: PLACE, object: cup}
    - {type: PLACE, object: apple}
