# The paper's multi-robot experiment, scenario 2, as this pipeline allows it: the continuous-valued grasp score.
# Table 1.5 m (x) by 1.0 m (y), centred at the origin, top at z = 0.625.
# pr2 (sideways gripper) stands on the -y side facing +y, baxter (top-down) on the +y side facing -y.
# Same objects and task as paper-1; the starts differ, and the tea set's goals lie mid-table (paper-1 lays
# them on pr2's side). Arms wait above their last goal (park_s) and choose from there, as the paper's did.
# The paper's own scenario 2 (the burger moving from baxter to pr2) cannot be built here: pr2's sideways score on
# the 4.5 cm burger is 0-20 wherever it stands, under min_grasp_score. The same element is shown on baxter's side:
# when baxter has placed the apple, its hand above the apple's goal, it chooses between the burger (a little
# nearer, but it scores it only ~81) and the sugar (~93), which pr2 scores 0 (it cannot carry it to its goal).
name: paper-2
description: >
  The paper's scenario 2 (continuous-valued grasp score), shown with the sugar: by distance alone baxter, at the
  apple's goal, takes the burger next, which is slightly nearer; with the grasp score it takes the sugar, which
  it grasps much better than the burger, and then the burger.
world:
  table_top: 0.625
  goal_tolerance: 0.05
  park_s: 2.0
objects:
  cup:      {shape: cylinder, size: [0.060, 0.060, 0.090], mass: 0.20, start: [ 0.40, -0.15], goal: [ 0.30,  0.14], color: [0.9, 0.9, 0.95, 1]}
  sugar:    {shape: cylinder, size: [0.055, 0.055, 0.080], mass: 0.15, start: [-0.20,  0.15], goal: [ 0.16,  0.18], color: [0.95, 0.95, 0.8, 1]}
  teapot:   {shape: cylinder, size: [0.060, 0.060, 0.130], mass: 0.35, start: [-0.20, -0.05], goal: [ 0.30, -0.02], color: [0.55, 0.3, 0.2, 1]}
  apple:    {shape: sphere,   size: [0.070, 0.070, 0.070], mass: 0.15, start: [ 0.10,  0.05], goal: [ 0.42,  0.06], color: [0.8, 0.1, 0.1, 1]}
  orange:   {shape: sphere,   size: [0.075, 0.075, 0.075], mass: 0.18, start: [-0.40, -0.25], goal: [ 0.42, -0.06], color: [1.0, 0.55, 0.0, 1]}
  burger:   {shape: cylinder, size: [0.060, 0.060, 0.045], mass: 0.12, start: [-0.12,  0.25], goal: [-0.42,  0.09], color: [0.6, 0.4, 0.15, 1]}
  sandwich: {shape: box,      size: [0.100, 0.075, 0.040], mass: 0.15, start: [ 0.20,  0.30], goal: [-0.42, -0.05], color: [0.95, 0.85, 0.6, 1]}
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
        - type: AND
          name: sweeten
          children:
            - {type: PLACE, object: sugar}
            - {type: PLACE, object: teapot}
    - type: THEN
      name: food
      children:
        - {type: PLACE, object: sandwich}
        - type: OR
          name: fruit
          children:
            - {type: PLACE, object: orange}
            - {type: PLACE, object: apple}
        - {type: PLACE, object: burger}
