# REMOVE-focused (SPEC "Evaluation"): one curtain (REMOVE). It closes the only doorway of an
# inner wall, so the robot must drive through it; the LiDAR sees it as a wall segment.
schema_version: 1
name: REMOVE-focused
description: a curtain closing the only doorway between the start and the goal
room:
  size_m: [9.0, 5.0]
  walls:
    - {name: partition_south, center_m: [4.5, 0.95], size_m: [0.10, 1.90, 2.5]}
    - {name: partition_north, center_m: [4.5, 4.05], size_m: [0.10, 1.90, 2.5]}
  obstacles:
    - {name: crate, center_m: [2.5, 0.6], size_m: [0.8, 0.6, 0.8], color_rgb: [150, 110, 70]}
    - {name: shelf, center_m: [6.5, 4.6], size_m: [1.2, 0.4, 1.6], color_rgb: [110, 80, 60]}
    - {name: bin, shape: cylinder, center_m: [7.0, 0.8], size_m: [0.4, 0.4, 0.7],
       color_rgb: [60, 110, 70]}
objects:
  - name: curtain
    category: curtain
    phrase: curtain hanging in the doorway
    action: REMOVE
    must_pass: true
    pose: {x_m: 4.5, y_m: 2.5}
    color_rgb: [70, 90, 150]
    parts:
      - {size_m: [0.03, 1.16, 1.95], z_m: 0.05}
start: {x_m: 1.0, y_m: 2.5, yaw_deg: 0.0}
goal: {x_m: 8.0, y_m: 2.5, yaw_deg: 0.0}
