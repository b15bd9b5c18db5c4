# Mixed-B (SPEC "Evaluation"): an angled curtain (REMOVE), one foam board (ADD), one floor-cable
# cluster (ADD), one traffic cone (EXTEND) and one extra plain box (ADD). Two staggered inner
# walls leave one diagonal gap, closed by the curtain hanging at an angle to the route, so the
# robot must drive through it. The box is only 0.40 m tall: a LiDAR at 0.6 m with its lowest beam
# 7 degrees down sees it from farther than about 1.6 m only, and a decaying obstacle layer
# forgets it as the robot closes in, which makes it an ADD instance (weakly represented).
schema_version: 1
name: Mixed-B
description: foam board and cable cluster, an angled curtain, then a cone and a low box
room:
  size_m: [11.0, 6.0]
  walls:
    - {name: partition_south, center_m: [5.5, 1.2], size_m: [0.10, 2.40, 2.5]}
    - {name: partition_north, center_m: [6.1, 4.8], size_m: [0.10, 2.40, 2.5]}
  obstacles:
    - {name: cabinet, center_m: [2.0, 0.5], size_m: [1.0, 0.5, 1.2], color_rgb: [120, 120, 135]}
    - {name: desk, center_m: [3.5, 5.4], size_m: [1.4, 0.7, 0.75], color_rgb: [150, 120, 90]}
    - {name: bin, shape: cylinder, center_m: [8.0, 5.4], size_m: [0.5, 0.5, 0.8],
       color_rgb: [60, 110, 70]}
objects:
  - name: foam_board
    category: foam board
    phrase: flat foam board on the floor
    action: ADD
    pose: {x_m: 2.6, y_m: 3.1, yaw_deg: 15.0}
    color_rgb: [235, 175, 185]
    parts:
      - {size_m: [0.90, 0.60, 0.01]}
  - name: cable_cluster
    category: floor cable
    phrase: black cables lying on the floor
    action: ADD
    pose: {x_m: 4.2, y_m: 2.8}
    color_rgb: [25, 25, 28]
    parts:
      - {size_m: [1.20, 0.025, 0.015], offset_m: [0.0, -0.10], yaw_deg: 80.0}
      - {size_m: [1.00, 0.02, 0.012], offset_m: [0.12, 0.05], yaw_deg: 95.0,
         color_rgb: [40, 40, 45]}
      - {size_m: [0.90, 0.03, 0.018], offset_m: [-0.10, 0.15], yaw_deg: 70.0,
         color_rgb: [35, 45, 80]}
  - name: curtain
    category: curtain
    phrase: curtain hanging across the passage
    action: REMOVE
    must_pass: true
    pose: {x_m: 5.8, y_m: 3.0, yaw_deg: 63.435}  # from partition_south's end to partition_north's
    color_rgb: [125, 40, 60]
    parts:
      - {size_m: [1.30, 0.03, 1.95], z_m: 0.05}
  - name: cone
    category: traffic cone
    phrase: orange traffic cone
    action: EXTEND
    mode: AROUND
    extent: medium
    pose: {x_m: 7.6, y_m: 3.6}
    color_rgb: [255, 105, 20]
    parts:
      - {shape: cylinder, size_m: [0.30, 0.30, 0.03], color_rgb: [200, 70, 15]}
      - {shape: cone, size_m: [0.26, 0.26, 0.60], z_m: 0.03, top_diameter_m: 0.04}
      - {shape: cylinder, size_m: [0.15, 0.15, 0.07], z_m: 0.34, color_rgb: [240, 240, 240]}
    keepout:  # AROUND: disc of radius r_obj + extent = 0.15 + 0.80
      - {kind: disc, center_m: [7.6, 3.6], radius_m: 0.95}
  - name: low_box
    category: cardboard box
    phrase: low cardboard box on the floor
    action: ADD
    pose: {x_m: 9.0, y_m: 2.2, yaw_deg: 5.0}
    color_rgb: [170, 130, 80]
    parts:
      - {size_m: [0.50, 0.50, 0.40]}
start: {x_m: 1.0, y_m: 3.0, yaw_deg: 0.0}
goal: {x_m: 10.0, y_m: 3.0, yaw_deg: 0.0}
