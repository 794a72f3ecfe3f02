# bench/bench_execution.py --scenario bench/scenarios/arm-models.yaml: one arm of each model at one table, every
# object carried to a goal near the middle that each of them reaches. Table 1.5 x 1.0 m at the origin.
name: arm-models
description: A Panda, a KUKA iiwa and an xArm6, each tried on the same random object poses.
world:
  table_top: 0.625
  goal_tolerance: 0.05
objects:
  cup:      {shape: cylinder, size: [0.060, 0.060, 0.090], mass: 0.20, start: [-0.10, -0.10], goal: [ 0.00, -0.08], color: [0.9, 0.9, 0.95, 1]}
  teapot:   {shape: cylinder, size: [0.060, 0.060, 0.130], mass: 0.35, start: [ 0.10, -0.10], goal: [ 0.00, -0.08], color: [0.55, 0.3, 0.2, 1]}
  burger:   {shape: cylinder, size: [0.060, 0.060, 0.045], mass: 0.12, start: [-0.10,  0.10], goal: [ 0.00, -0.08], color: [0.6, 0.4, 0.15, 1]}
  sandwich: {shape: box,      size: [0.100, 0.075, 0.040], mass: 0.15, start: [ 0.10,  0.10], goal: [ 0.00, -0.08], color: [0.95, 0.85, 0.6, 1]}
  apple:    {shape: sphere,   size: [0.070, 0.070, 0.070], mass: 0.15, start: [ 0.00,  0.20], goal: [ 0.00, -0.08], color: [0.8, 0.1, 0.1, 1]}
teammates:
  - {name: franka,   model: panda, base: [-0.35, -0.62,  90.0], gripper: {orientation: top-down, max_opening: 0.080}}
  - {name: kuka,     model: iiwa,  base: [ 0.35, -0.62,  90.0], gripper: {orientation: top-down, max_opening: 0.100}}
  - {name: ufactory, model: xarm6, base: [ 0.00,  0.55, -90.0], gripper: {orientation: top-down, max_opening: 0.085}}
metric:
  mode: distance-and-grasp
task:
  type: AND
  name: all
  children:
    - {type: PLACE, object: cup}
    - {type: PLACE, object: teapot}
    - {type: PLACE, object: burger}
    - {type: PLACE, object: sandwich}
    - {type: PLACE, object: apple}
