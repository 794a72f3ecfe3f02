# The paper's multi-robot experiment, scenario 3, as this pipeline allows it: a mix of scenarios 1 and 2.
# Table 1.5 m (x) by 1.0 m (y), centred at the origin, top at z = 0.625.
# pr2 (sideways gripper) stands on the -y side facing +y, baxter (top-down) on the +y side facing -y.
# Same objects and task as paper-1; the starts differ, and the tea set's goals lie mid-table (paper-1 lays
# them on pr2's side).
# The paper's apple (to pr2 by distance) cannot happen here: only baxter can take the sandwich, so baxter is free
# the moment the fruit becomes eligible, before pr2 (slower, sideways) has finished the cup, and takes a fruit.
# Instead the burger plays that part: after the fruit baxter chooses between the sugar, nearer but at the edge of
# what its grasp filter accepts (score 0-25 then, though the arm can do it), and the burger (~86; pr2 0: too short
# for its sideways jaws). By distance pr2 reaches for the sugar (it cannot carry it to its goal) and baxter for the
# orange (out of its reach), and both fail; with the grasp score baxter takes the apple, then the burger and
# then the sugar, which pr2 scores 0, and pr2 tries neither. Arms wait above their last goal (park_s) and choose
# from there, as the paper's did.
name: paper-3
description: >
  The paper's scenario 3: by distance alone pr2 tries the far sugar, which it cannot carry to its goal, and baxter
  the orange, out of its reach, and both fail; with the grasp score baxter takes the apple, then the burger (it
  scores the nearer sugar, at the edge of its reach, low then) and the sugar after it, and pr2 takes neither (it
  scores both 0).
world:
  table_top: 0.625
  goal_tolerance: 0.05
  park_s: 2.0
objects:
  cup:      {shape: cylinder, size: [0.060, 0.060, 0.090], mass: 0.20, start: [ 0.40, -0.15], goal: [ 0.30,  0.14], color: [0.9, 0.9, 0.95, 1]}
  sugar:    {shape: cylinder, size: [0.055, 0.055, 0.080], mass: 0.15, start: [-0.20,  0.25], goal: [ 0.16,  0.18], color: [0.95, 0.95, 0.8, 1]}
  teapot:   {shape: cylinder, size: [0.060, 0.060, 0.130], mass: 0.35, start: [-0.20, -0.05], goal: [ 0.30, -0.02], color: [0.55, 0.3, 0.2, 1]}
  apple:    {shape: sphere,   size: [0.070, 0.070, 0.070], mass: 0.15, start: [ 0.10,  0.05], goal: [ 0.42,  0.06], color: [0.8, 0.1, 0.1, 1]}
  orange:   {shape: sphere,   size: [0.075, 0.075, 0.075], mass: 0.18, start: [-0.40, -0.25], goal: [ 0.42, -0.06], color: [1.0, 0.55, 0.0, 1]}
  burger:   {shape: cylinder, size: [0.060, 0.060, 0.045], mass: 0.12, start: [ 0.40,  0.25], goal: [-0.42,  0.09], color: [0.6, 0.4, 0.15, 1]}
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
