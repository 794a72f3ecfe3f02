# Three robots around one table with ten objects, for bench/bench_speed.py: written as a new user would (not tuned
# to an outcome). pr2 (narrower jaws), baxter and tiago all grasp top-down.
name: three-robots
world:
  table_top: 0.625
  goal_tolerance: 0.05
objects:
  cup:      {shape: cylinder, size: [0.060, 0.060, 0.090], mass: 0.20, start: [-0.33, -0.10], goal: [-0.42, -0.32], color: [0.9, 0.9, 0.95, 1]}
  mug:      {shape: cylinder, size: [0.065, 0.065, 0.085], mass: 0.25, start: [-0.10, -0.12], goal: [ 0.00, -0.33], color: [0.3, 0.5, 0.8, 1]}
  sugar:    {shape: cylinder, size: [0.055, 0.055, 0.080], mass: 0.15, start: [ 0.15, -0.12], goal: [ 0.25, -0.33], color: [0.95, 0.95, 0.8, 1]}
  teapot:   {shape: cylinder, size: [0.060, 0.060, 0.130], mass: 0.35, start: [-0.55,  0.05], goal: [-0.60, -0.30], color: [0.55, 0.3, 0.2, 1]}
  apple:    {shape: sphere,   size: [0.070, 0.070, 0.070], mass: 0.15, start: [-0.40,  0.14], goal: [-0.40,  0.32], color: [0.8, 0.1, 0.1, 1]}
  orange:   {shape: sphere,   size: [0.075, 0.075, 0.075], mass: 0.18, start: [-0.10,  0.12], goal: [ 0.00,  0.32], color: [1.0, 0.55, 0.0, 1]}
  burger:   {shape: cylinder, size: [0.060, 0.060, 0.045], mass: 0.12, start: [ 0.15,  0.12], goal: [ 0.25,  0.32], color: [0.6, 0.4, 0.15, 1]}
  sandwich: {shape: box,      size: [0.100, 0.075, 0.040], mass: 0.15, start: [ 0.40,  0.10], goal: [ 0.50,  0.32], color: [0.95, 0.85, 0.6, 1]}
  plate:    {shape: cylinder, size: [0.070, 0.070, 0.030], mass: 0.20, start: [-0.25,  0.00], goal: [-0.62,  0.28], color: [0.95, 0.95, 0.95, 1]}
  box:      {shape: box,      size: [0.060, 0.060, 0.060], mass: 0.15, start: [ 0.35, -0.08], goal: [ 0.05,  0.00], color: [0.3, 0.7, 0.3, 1]}
teammates:
  - {name: pr2,    model: panda, base: [-0.20, -0.62,  90.0], gripper: {orientation: top-down, max_opening: 0.070}}
  - {name: baxter, model: panda, base: [-0.20,  0.55, -90.0], gripper: {orientation: top-down, max_opening: 0.080}}
  - {name: tiago,  model: panda, base: [ 0.62,  0.00, 180.0], gripper: {orientation: top-down, max_opening: 0.080}}
metric:
  w_distance: 1.0
  w_grasp: 0.02
  mode: distance-and-grasp
task:
  type: AND
  name: tidy
  children:
    - type: THEN
      name: tea
      children:
        - {type: PLACE, object: cup}
        - {type: PLACE, object: teapot}
        - {type: PLACE, object: sugar}
    - type: AND
      name: dishes
      children:
        - {type: PLACE, object: mug}
        - {type: PLACE, object: plate}
        - {type: PLACE, object: box}
    - type: AND
      name: food
      children:
        - {type: PLACE, object: apple}
        - {type: PLACE, object: orange}
        - {type: PLACE, object: burger}
        - {type: PLACE, object: sandwich}
