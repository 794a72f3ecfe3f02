# A short two-robot task for the soak and crash tests (tests/test_soak.py): THEN, AND and OR over four objects
# both robots handle reliably (multi-robot-1's cup, sugar, burger and apple; the apple is baxter's alone).
name: two-robots-small
world:
  table_top: 0.625
  goal_tolerance: 0.05
objects:
  cup:    {shape: cylinder, size: [0.060, 0.060, 0.090], mass: 0.20, start: [-0.12, -0.03], goal: [ 0.30,  0.14], color: [0.9, 0.9, 0.95, 1]}
  sugar:  {shape: cylinder, size: [0.055, 0.055, 0.080], mass: 0.15, start: [ 0.04, -0.04], goal: [ 0.16,  0.18], color: [0.95, 0.95, 0.8, 1]}
  burger: {shape: cylinder, size: [0.060, 0.060, 0.045], mass: 0.12, start: [-0.32, -0.14], goal: [-0.42,  0.09], color: [0.6, 0.4, 0.15, 1]}
  apple:  {shape: sphere,   size: [0.070, 0.070, 0.070], mass: 0.15, start: [-0.03,  0.08], goal: [ 0.42,  0.06], color: [0.8, 0.1, 0.1, 1]}
teammates:
  - {name: pr2,    model: panda, base: [0.0, -0.62,  90.0], gripper: {orientation: sideways, max_opening: 0.065}}
  - {name: baxter, model: panda, base: [0.0,  0.55, -90.0], gripper: {orientation: top-down, max_opening: 0.080}}
metric:
  w_distance: 1.0
  w_grasp: 0.02
  mode: distance
task:
  type: THEN
  name: serve
  children:
    - type: AND
      name: first
      children:
        - {type: PLACE, object: cup}
        - {type: PLACE, object: burger}
    - type: OR
      name: last
      children:
        - {type: PLACE, object: sugar}
        - {type: PLACE, object: apple}
