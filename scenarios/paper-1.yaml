# The paper's multi-robot experiment, scenario 1: the sandwich and the orange lie nearest the sideways robot.
# Table 1.5 m (x) by 1.0 m (y), centred at the origin, top at z = 0.625.
# pr2 (sideways gripper) stands on the -y side facing +y, baxter (top-down) on the +y side facing -y.
# The cup lies nearer baxter's gripper than the sandwich (so by distance baxter goes for it and pr2 for the
# sandwich), the sugar beside pr2, the teapot beside baxter, the orange nearest pr2. The tea set is laid on pr2's
# side of the table, beyond baxter's reach, and placed in a row that keeps each of pr2's approaches clear of the
# others (`hrteam scores` at every stage): baxter's filter zeroes the tea set, pr2's the sandwich, so with the
# grasp score each robot has one first object and the allocation does not rest on who claims first.
# Arms wait above their last goal (park_s) and choose from there, as the paper's did.
name: paper-1
description: >
  The paper's scenario 1: by distance alone the sideways pr2 goes for the sandwich, nearest it but too wide for
  its jaws that way, and baxter for the cup, whose goal it cannot reach; with the grasp score the sandwich goes
  to baxter and the tea set (cup, sugar, teapot) to pr2, the paper's allocation.
world:
  table_top: 0.625
  goal_tolerance: 0.05
  park_s: 2.0
objects:
  cup:      {shape: cylinder, size: [0.060, 0.060, 0.090], mass: 0.20, start: [ 0.20,  0.15], goal: [ 0.44, -0.30], color: [0.9, 0.9, 0.95, 1]}
  sugar:    {shape: cylinder, size: [0.055, 0.055, 0.080], mass: 0.15, start: [ 0.38, -0.18], goal: [ 0.24, -0.30], color: [0.95, 0.95, 0.8, 1]}
  teapot:   {shape: cylinder, size: [0.060, 0.060, 0.130], mass: 0.35, start: [ 0.05,  0.22], goal: [ 0.04, -0.30], color: [0.55, 0.3, 0.2, 1]}
  apple:    {shape: sphere,   size: [0.070, 0.070, 0.070], mass: 0.15, start: [-0.12,  0.22], goal: [ 0.42,  0.06], color: [0.8, 0.1, 0.1, 1]}
  orange:   {shape: sphere,   size: [0.075, 0.075, 0.075], mass: 0.18, start: [-0.12, -0.25], goal: [ 0.42, -0.06], color: [1.0, 0.55, 0.0, 1]}
  burger:   {shape: cylinder, size: [0.060, 0.060, 0.045], mass: 0.12, start: [-0.15, -0.02], goal: [-0.42,  0.09], color: [0.6, 0.4, 0.15, 1]}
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
