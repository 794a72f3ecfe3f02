# One arm of each model at one table, each with cylinders in front of it: what tests/test_arm_models.py picks.
# Table 1.5 m (x) by 1.0 m (y), centred at the origin, top at z = 0.625.
name: arm-models
description: A Panda, a KUKA iiwa and an xArm6 each move two cylinders in front of them.
world:
  table_top: 0.625
  goal_tolerance: 0.05
objects:
  tin:     {shape: cylinder, size: [0.060, 0.060, 0.090], mass: 0.20, start: [-0.45, -0.25], goal: [-0.30, -0.20], color: [0.9, 0.9, 0.95, 1]}
  can:     {shape: cylinder, size: [0.055, 0.055, 0.080], mass: 0.15, start: [ 0.10, -0.22], goal: [ 0.25, -0.18], color: [0.95, 0.95, 0.8, 1]}
  jar:     {shape: cylinder, size: [0.060, 0.060, 0.100], mass: 0.25, start: [ 0.10,  0.22], goal: [ 0.25,  0.15], color: [0.55, 0.3, 0.2, 1]}
  pot:     {shape: cylinder, size: [0.070, 0.070, 0.080], mass: 0.30, start: [-0.45,  0.22], goal: [-0.30,  0.18], color: [0.6, 0.4, 0.15, 1]}
teammates:
  - {name: franka, model: panda, base: [-0.45, -0.62,  90.0], gripper: {orientation: top-down, max_opening: 0.080}}
  - {name: kuka,   model: iiwa,  base: [ 0.15, -0.62,  90.0], gripper: {orientation: top-down, max_opening: 0.100}}
  - {name: ufactory, model: xarm6, base: [ 0.15, 0.55, -90.0], gripper: {orientation: top-down, max_opening: 0.085}}
  - {name: franka2, model: panda, base: [-0.45, 0.55, -90.0], gripper: {orientation: top-down, max_opening: 0.080}}
metric:
  mode: distance
task:
  type: AND
  name: clear
  children:
    - {type: PLACE, object: tin}
    - {type: PLACE, object: can}
    - {type: PLACE, object: jar}
    - {type: PLACE, object: pot}
