# Mesh objects on the multi-robot-1 table: pybullet_data's mug, duck and one of its random meshes, referenced in
# place from the installed pybullet_data (zlib licence, bullet3); the project ships no mesh.
# pr2 (sideways gripper) stands on the -y side facing +y, baxter (top-down) on the +y side facing -y.
name: mesh-objects
description: >
  Two arms place three mesh objects, none of them half-turn symmetric: the mug (its handle), the duck and a
  random block (random_urdfs/009, 3 x 9 x 3 cm).
world:
  table_top: 0.625
  goal_tolerance: 0.05
objects:
  mug:  {shape: mesh, mesh: objects/mug.urdf, scale: 0.7, mass: 0.20, start: [-0.12, -0.03],
         goal: [0.30, 0.14], color: [0.9, 0.3, 0.3, 1]}
  duck: {shape: mesh, mesh: duck_vhacd.urdf, mesh_rpy: [90, 0, 0], mass: 0.10, start: [0.04, 0.10], start_yaw: 90,
         goal: [0.30, -0.02], color: [1.0, 0.85, 0.2, 1]}
  blob: {shape: mesh, mesh: random_urdfs/009/009.urdf, mass: 0.10, start: [-0.30, 0.12], goal: [-0.42, -0.05],
         color: [0.3, 0.5, 0.9, 1]}
teammates:
  - {name: pr2,    model: panda, base: [0.0, -0.62,  90.0], gripper: {orientation: sideways, max_opening: 0.065}}
  - {name: baxter, model: panda, base: [0.0,  0.55, -90.0], gripper: {orientation: top-down, max_opening: 0.080}}
metric:
  w_distance: 1.0
  w_grasp: 0.02
  mode: distance-and-grasp
task:
  type: AND
  name: put-away
  children:
    - {type: PLACE, object: mug}
    - {type: PLACE, object: duck}
    - {type: PLACE, object: blob}
