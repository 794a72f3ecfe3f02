# A mixed team around one table: a Franka Panda, a KUKA iiwa and an xArm6 fixed at its edge, and a Panda on a
# Clearpath Husky that drives round the free end. Table 1.5 m (x) by 1.0 m (y), centred at the origin, top at
# z = 0.625. The kettlebell (6 kg) is over the Panda's 3 kg and the xArm6's 5 kg payload: only the iiwa lifts it.
name: mixed-team
description: >
  Four different robots clear a table: tea (the cup first, then the can and the jar in any order), a piece of
  fruit (the apple or the orange), the kettlebell, the teapot and three meshes: a mug
  (scored on what the cameras see: it is not half-turn symmetric), a football and a die.
world:
  table_top: 0.625
  goal_tolerance: 0.05
objects:
  cup:        {shape: cylinder, size: [0.060, 0.060, 0.090], mass: 0.20, start: [-0.55, -0.30], goal: [-0.60, -0.05], color: [0.9, 0.9, 0.95, 1]}
  can:        {shape: cylinder, size: [0.055, 0.055, 0.080], mass: 0.15, start: [ 0.00, -0.17], goal: [ 0.04,  0.00], color: [0.95, 0.95, 0.8, 1]}
  jar:        {shape: cylinder, size: [0.060, 0.060, 0.100], mass: 0.25, start: [-0.55,  0.30], goal: [-0.55,  0.08], color: [0.55, 0.3, 0.2, 1]}
  kettlebell: {shape: box,      size: [0.070, 0.070, 0.080], mass: 6.0,  start: [ 0.45, -0.10], goal: [ 0.45,  0.10], color: [0.2, 0.2, 0.2, 1]}
  apple:      {shape: sphere,   size: [0.070, 0.070, 0.070], mass: 0.15, start: [ 0.62,  0.35], goal: [ 0.64,  0.15], color: [0.8, 0.1, 0.1, 1]}
  orange:     {shape: sphere,   size: [0.075, 0.075, 0.075], mass: 0.18, start: [ 0.65, -0.30], goal: [ 0.65, -0.08], color: [1.0, 0.55, 0.0, 1]}
  teapot:     {shape: cylinder, size: [0.060, 0.060, 0.130], mass: 0.35, start: [ 0.30,  0.32], goal: [ 0.46,  0.32], color: [0.55, 0.3, 0.2, 1]}
  # meshes from the installed pybullet_data (zlib licence, bullet3), used in place: the project ships none
  mug:        {shape: mesh, mesh: objects/mug.urdf, scale: 0.7, mass: 0.20, start: [-0.35, -0.30], goal: [-0.35, -0.05], color: [0.9, 0.3, 0.3, 1]}
  ball:       {shape: mesh, mesh: soccerball.obj, scale: 0.065, symmetric: true, round: true, mass: 0.10, start: [-0.35,  0.30], goal: [-0.35,  0.10], color: [0.95, 0.95, 0.95, 1]}
  die:        {shape: mesh, mesh: cube.obj, scale: 0.05, symmetric: true, mass: 0.05, start: [ 0.25, -0.10], goal: [ 0.25,  0.10], color: [0.3, 0.5, 0.9, 1]}
teammates:
  - {name: franka,   model: panda,       base: [-0.35, -0.62,  90.0], gripper: {orientation: top-down, max_opening: 0.080}}
  - {name: kuka,     model: iiwa,        base: [ 0.35, -0.62,  90.0], gripper: {orientation: top-down, max_opening: 0.100}}
  - {name: ufactory, model: xarm6,       base: [-0.35,  0.55, -90.0], gripper: {orientation: top-down, max_opening: 0.085}}
  - {name: husky,    model: husky-panda, base: [ 1.10, -0.80,   0.0], gripper: {orientation: top-down, max_opening: 0.080}}
metric:
  w_distance: 1.0
  w_grasp: 0.02
  mode: distance-and-grasp
task:
  type: AND
  name: clear-table
  children:
    - type: THEN
      name: tea
      children:
        - {type: PLACE, object: cup}
        - type: AND
          name: sweeten
          children:
            - {type: PLACE, object: can}
            - {type: PLACE, object: jar}
    - type: OR
      name: fruit
      children:
        - {type: PLACE, object: apple}
        - {type: PLACE, object: orange}
    - {type: PLACE, object: kettlebell}
    - {type: PLACE, object: teapot}
    - type: AND
      name: toys
      children:
        - {type: PLACE, object: mug}
        - {type: PLACE, object: ball}
        - {type: PLACE, object: die}
