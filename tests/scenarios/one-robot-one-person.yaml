# One robot and one person, for the coordination-case tests (tests/test_e2e_coordination.py), which adjust the
# person's script, speed and reaction per case. baxter (top-down) sits at the -y side, the person at the +x end.
# cup: baxter's nearest object, near the person too; sugar: the other object, nearer baxter than the person.
name: one-robot-one-person
world:
  table_top: 0.625
  goal_tolerance: 0.05
objects:
  cup:    {shape: cylinder, size: [0.060, 0.060, 0.090], mass: 0.20, start: [ 0.15,  0.25], goal: [-0.32,  0.15], color: [0.9, 0.9, 0.95, 1]}
  sugar:  {shape: cylinder, size: [0.055, 0.055, 0.080], mass: 0.15, start: [-0.25, -0.05], goal: [-0.35, -0.05], color: [0.95, 0.95, 0.8, 1]}
teammates:
  - {name: baxter, model: panda, base: [0.0, 0.55, -90.0], gripper: {orientation: top-down, max_opening: 0.080}}
humans:
  - name: person
    base: [0.85, 0.0, 180.0]
    policy:
      reaction_s: 0.3
      reaction_sd: 0.0
      reach_speed: 0.6
      curvature: 0.05
      timing_noise: 0.0
      answer: continue
      answer_delay_s: 0.5
      script:
        - {object: cup, answer: continue}
metric:
  w_distance: 1.0
  mode: distance
task:
  type: AND
  name: serve
  children:
    - {type: PLACE, object: cup}
    - {type: PLACE, object: sugar}
