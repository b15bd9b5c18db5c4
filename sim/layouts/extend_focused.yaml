# EXTEND-focused (SPEC "Evaluation"): two traffic cones and a box carrying a no-entry sign (all
# EXTEND), one floor cable (ADD). The cones want a disc around them (AROUND); the sign forbids
# the area behind the box as seen from the route (BEHIND, u from the start to the box).
schema_version: 1
name: EXTEND-focused
description: two cones and a no-entry box on the straight route, a floor cable before the goal
room:
  size_m: [10.0, 6.0]
  obstacles:
    - {name: shelf, center_m: [2.0, 5.5], size_m: [1.4, 0.5, 1.6], color_rgb: [110, 80, 60]}
    - {name: crate, center_m: [5.5, 0.6], size_m: [0.8, 0.8, 0.8], color_rgb: [150, 110, 70]}
    - {name: column, shape: cylinder, center_m: [8.0, 4.8], size_m: [0.4, 0.4, 2.5],
       color_rgb: [170, 170, 175]}
objects:
  - name: cone_1
    category: traffic cone
    phrase: orange traffic cone
    action: EXTEND
    mode: AROUND
    extent: small
    pose: {x_m: 3.0, y_m: 3.2}
    color_rgb: [255, 105, 20]
    parts: &cone
      - {shape: cylinder, size_m: [0.30, 0.30, 0.03], color_rgb: [200, 70, 15]}
      - {shape: cone, size_m: [0.26, 0.26, 0.60], z_m: 0.03, top_diameter_m: 0.04}
      - {shape: cylinder, size_m: [0.15, 0.15, 0.07], z_m: 0.34, color_rgb: [240, 240, 240]}
    keepout:  # AROUND: disc of radius r_obj + extent = 0.15 + 0.30
      - {kind: disc, center_m: [3.0, 3.2], radius_m: 0.45}
  - name: cone_2
    category: traffic cone
    phrase: orange traffic cone
    action: EXTEND
    mode: AROUND
    extent: small
    pose: {x_m: 4.4, y_m: 2.6}
    color_rgb: [255, 105, 20]
    parts: *cone
    keepout:
      - {kind: disc, center_m: [4.4, 2.6], radius_m: 0.45}
  - name: no_entry_box
    category: no-entry box
    phrase: box with a no-entry sign
    action: EXTEND
    mode: BEHIND
    extent: medium
    pose: {x_m: 6.4, y_m: 3.0}
    color_rgb: [230, 190, 40]
    parts:
      - {size_m: [0.50, 0.50, 0.60]}
      - {shape: cylinder, size_m: [0.03, 0.03, 0.45], z_m: 0.60, color_rgb: [90, 90, 90]}
      - {size_m: [0.02, 0.30, 0.30], offset_m: [-0.02, 0.0], z_m: 1.05, color_rgb: [210, 30, 30]}
      - {size_m: [0.005, 0.20, 0.05], offset_m: [-0.0325, 0.0], z_m: 1.175,
         color_rgb: [245, 245, 245]}
    keepout:  # BEHIND, u = +x: from the far side x 6.65 on by 0.80, half-width r_obj 0.354
      - {kind: polygon, vertices_m: [[6.65, 2.646], [7.45, 2.646], [7.45, 3.354], [6.65, 3.354]]}
      - {kind: polygon, vertices_m: [[6.15, 2.75], [6.65, 2.75], [6.65, 3.25], [6.15, 3.25]]}
  - name: cable
    category: floor cable
    phrase: black cable lying on the floor
    action: ADD
    pose: {x_m: 7.8, y_m: 2.1, yaw_deg: 40.0}
    color_rgb: [25, 25, 28]
    parts:
      - {size_m: [1.30, 0.03, 0.015]}
start: {x_m: 1.0, y_m: 3.0, yaw_deg: 0.0}
goal: {x_m: 8.8, y_m: 3.0, yaw_deg: 0.0}
