# The paper's multi-robot experiment, scenario 2: the continuous-valued grasp score.
# Table 1.5 m (x) by 1.0 m (y), centred at the origin, top at z = 0.625.
# pr2 (sideways gripper) stands on the -y side facing +y, baxter (top-down) on the +y side facing -y.
# The burger stands on pr2's side, with the teapot 10 cm behind it on the line to baxter's head camera (at about
# (0.30, 0.70), 0.55 m above the table): baxter sees the burger half hidden and its best top-down grasp of what it
# sees scores ~37; pr2 sees it whole and scores it ~95 (`hrteam scores paper-2`). When baxter has placed the
# apple its hand waits above the apple's goal (park_s), from where the burger is slightly nearer than the teapot
# (inverse distances 4.4 and 4.0): by distance baxter takes the burger; with the grasp score the teapot
# (4.0 + 0.02 * 94 against 4.4 + 0.02 * 37), and pr2, whose filter zeroes the sugar and the teapot (it cannot
# carry them to their goals), has been waiting since the cup for the burger. Baxter gives the burger up while
# it scores it under ~70. The score is steep in the teapot's place (1-2 cm across the line of sight takes it
# from 0 to ~60); the teapot stands 1.5 cm off that line, and anywhere from 1.5 cm on the other side of it to
# 3 cm on this side (5 mm steps) keeps baxter's score under 70.
# The burger is 7.5 cm tall here (4.5 cm in the other scenarios): a level sideways panda hand keeps its grasp
# centre at least 5 cm above the table, so pr2 scores a 4.5 cm burger at most 8 anywhere.
# The burger's goal lies clear of the sandwich's, so that pr2's sideways hand can set it down beside it.
name: paper-2
description: >
  The paper's scenario 2 (continuous-valued grasp score): when baxter has placed the apple the burger is slightly
  nearer its hand than the teapot, so by distance alone baxter takes the burger; but baxter sees the burger half
  hidden behind the teapot and scores it ~37, where pr2 scores it ~95, so with the grasp score baxter takes the
  teapot and pr2 the burger.
world:
  table_top: 0.625
  goal_tolerance: 0.05
  park_s: 2.0
objects:
  cup:      {shape: cylinder, size: [0.060, 0.060, 0.090], mass: 0.20, start: [ 0.40, -0.20], goal: [ 0.32,  0.05], color: [0.9, 0.9, 0.95, 1]}
  sugar:    {shape: cylinder, size: [0.055, 0.055, 0.080], mass: 0.15, start: [-0.05,  0.28], goal: [ 0.16,  0.18], color: [0.95, 0.95, 0.8, 1]}
  teapot:   {shape: cylinder, size: [0.060, 0.060, 0.130], mass: 0.35, start: [ 0.140, 0.000], goal: [ 0.10,  0.22], color: [0.55, 0.3, 0.2, 1]}
  apple:    {shape: sphere,   size: [0.070, 0.070, 0.070], mass: 0.15, start: [-0.15, -0.05], goal: [ 0.26, -0.20], color: [0.8, 0.1, 0.1, 1]}
  orange:   {shape: sphere,   size: [0.075, 0.075, 0.075], mass: 0.18, start: [-0.40, -0.25], goal: [ 0.42, -0.06], color: [1.0, 0.55, 0.0, 1]}
  burger:   {shape: cylinder, size: [0.060, 0.060, 0.075], mass: 0.12, start: [ 0.10, -0.10], goal: [-0.30,  0.12], color: [0.6, 0.4, 0.15, 1]}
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
