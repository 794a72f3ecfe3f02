# The paper's human-robot task: burger and cup first (any order), then teapot and sugar (any order).
# Goals: burger and teapot on the human's side of the table (+x end), cup and sugar on the opposite side.
# The cup starts off the person's line to the teapot (at (0.00, 0.18) the two lay 3 degrees apart from the
# person's hand, and intent could only be told late in the reach).
# The sugar starts at (0.08, -0.08): at (0.05, -0.18) it was 0.37 m from the pr2 base, too close for a sideways grasp.
# A person sits at the +x end of the table; their script replays the paper's run (Section 3.2.1): they first go
# for the cup and concede it when the robot asks, later they go for the teapot and continue when asked.
name: human-robot
description: >
  THEN(AND(PLACE-burger, PLACE-cup), AND(PLACE-teapot, PLACE-sugar)) with the paper's goal locations.
world:
  table_top: 0.625
  goal_tolerance: 0.05
objects:
  cup:    {shape: cylinder, size: [0.060, 0.060, 0.090], mass: 0.20, start: [ 0.10,  0.25], goal: [-0.32,  0.08], color: [0.9, 0.9, 0.95, 1]}
  sugar:  {shape: cylinder, size: [0.055, 0.055, 0.080], mass: 0.15, start: [ 0.10, -0.02], goal: [-0.32, -0.08], color: [0.95, 0.95, 0.8, 1]}
  teapot: {shape: cylinder, size: [0.060, 0.060, 0.130], mass: 0.35, start: [-0.12,  0.16], goal: [ 0.32, -0.08], color: [0.55, 0.3, 0.2, 1]}
  burger: {shape: cylinder, size: [0.060, 0.060, 0.045], mass: 0.12, start: [-0.12,  0.00], goal: [ 0.32,  0.08], color: [0.6, 0.4, 0.15, 1]}
teammates:
  - {name: pr2,    model: panda, base: [0.0, -0.62,  90.0], gripper: {orientation: sideways, max_opening: 0.065}}
  - {name: baxter, model: panda, base: [0.0,  0.55, -90.0], gripper: {orientation: top-down, max_opening: 0.080}}
humans:
  - name: human
    base: [0.85, 0.0, 180.0]
    policy:
      reaction_s: 0.8
      reaction_sd: 0.2
      reach_speed: 0.5
      curvature: 0.08
      timing_noise: 0.1
      answer: continue
      answer_delay_s: 1.0
      script:
        - {object: cup, answer: concede}
        - {object: teapot, answer: continue}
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
        - {type: PLACE, object: burger}
        - {type: PLACE, object: cup}
    - type: AND
      name: then
      children:
        - {type: PLACE, object: teapot}
        - {type: PLACE, object: sugar}
