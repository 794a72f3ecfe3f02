# The shipped failed-action scenario cut to three objects for CI (tests/test_e2e_grasp_and_people.py): by
# distance pr2 goes for the sandwich, too wide for its sideways jaws, fails, and the team hands it to baxter.
name: failed-action-small
world:
  table_top: 0.625
  goal_tolerance: 0.05
objects:
  cup:      {shape: cylinder, size: [0.060, 0.060, 0.090], mass: 0.20, start: [ 0.00,  0.14], goal: [ 0.30,  0.14], color: [0.9, 0.9, 0.95, 1]}
  sugar:    {shape: cylinder, size: [0.055, 0.055, 0.080], mass: 0.15, start: [ 0.18,  0.05], goal: [ 0.16,  0.18], color: [0.95, 0.95, 0.8, 1]}
  sandwich: {shape: box,      size: [0.100, 0.075, 0.040], mass: 0.15, start: [-0.28, -0.10], goal: [-0.42, -0.05], color: [0.95, 0.85, 0.6, 1]}
teammates:
  - {name: pr2,    model: panda, base: [0.0, -0.62,  90.0], gripper: {orientation: sideways, max_opening: 0.065}}
  - {name: baxter, model: panda, base: [0.0,  0.55, -90.0], gripper: {orientation: top-down, max_opening: 0.080}}
metric:
  w_distance: 1.0
  w_grasp: 0.02
  mode: distance
task:
  type: AND
  name: set-table
  children:
    - type: THEN
      name: tea
      children:
        - {type: PLACE, object: cup}
        - {type: PLACE, object: sugar}
    - {type: PLACE, object: sandwich}
