# ADD-focused (SPEC "Evaluation"): one foam board and two floor cables (all ADD), each lower than
# the LiDAR's lowest beam reaches at any useful range, so the geometric map misses them.
schema_version: 1
name: ADD-focused
description: a flat foam board and two floor cables across the straight route
room:
  size_m: [10.0, 5.0]
  obstacles:
    - {name: column, shape: cylinder, center_m: [2.0, 0.6], size_m: [0.4, 0.4, 2.5],
       color_rgb: [170, 170, 175]}
    - {name: shelf, center_m: [5.0, 4.7], size_m: [1.5, 0.4, 1.8], color_rgb: [110, 80, 60]}
    - {name: crate, center_m: [7.5, 0.5], size_m: [0.6, 0.6, 0.9], color_rgb: [150, 110, 70]}
objects:
  - name: foam_board
    category: foam board
    phrase: flat foam board on the floor
    action: ADD
    pose: {x_m: 3.0, y_m: 2.4, yaw_deg: 10.0}
    color_rgb: [235, 175, 185]
    parts:
      - {size_m: [0.90, 0.60, 0.01]}
  - name: cable_1
    category: floor cable
    phrase: black cable lying on the floor
    action: ADD
    pose: {x_m: 5.0, y_m: 2.6, yaw_deg: 85.0}
    color_rgb: [25, 25, 28]
    parts:
      - {size_m: [1.60, 0.03, 0.015]}
  - name: cable_2
    category: floor cable
    phrase: black cable lying on the floor
    action: ADD
    pose: {x_m: 6.9, y_m: 2.3, yaw_deg: 60.0}
    color_rgb: [30, 35, 70]
    parts:
      - {size_m: [1.30, 0.025, 0.012]}
start: {x_m: 1.0, y_m: 2.5, yaw_deg: 0.0}
goal: {x_m: 8.5, y_m: 2.5, yaw_deg: 0.0}
