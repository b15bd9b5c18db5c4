# Mixed-A (SPEC "Evaluation"): two traffic cones (EXTEND), one curtain (REMOVE), one floor cable
# (ADD). An inner wall splits the room; its only doorway is closed by the curtain, so the route
# from start to goal must pass through it. The cones stand on the straight route before the
# doorway, the cable lies across it after the doorway. Schema: README.md beside this file.
schema_version: 1
name: Mixed-A
description: two traffic cones and a curtained doorway, then a floor cable across the route
room:
  size_m: [10.0, 5.0]
  walls:
    - {name: partition_south, center_m: [6.0, 0.95], size_m: [0.10, 1.90, 2.5]}
    - {name: partition_north, center_m: [6.0, 4.05], size_m: [0.10, 1.90, 2.5]}
  obstacles:
    - {name: shelf, center_m: [2.5, 4.6], size_m: [1.2, 0.4, 1.6], color_rgb: [110, 80, 60]}
    - {name: bin, shape: cylinder, center_m: [4.5, 0.5], size_m: [0.4, 0.4, 0.6],
       color_rgb: [60, 110, 70]}
    - {name: table, center_m: [8.5, 0.6], size_m: [0.8, 0.6, 0.75], color_rgb: [150, 120, 90]}
objects:
  - name: cone_1
    category: traffic cone
    phrase: orange traffic cone
    action: EXTEND
    mode: AROUND
    extent: small
    pose: {x_m: 2.8, y_m: 2.7}
    color_rgb: [255, 105, 20]
    parts: &cone
      - {shape: cylinder, size_m: [0.30, 0.30, 0.03], color_rgb: [200, 70, 15]}
      - {shape: cone, size_m: [0.26, 0.26, 0.60], z_m: 0.03, top_diameter_m: 0.04}
      - {shape: cylinder, size_m: [0.15, 0.15, 0.07], z_m: 0.34, color_rgb: [240, 240, 240]}
    keepout:  # AROUND: disc of radius r_obj + extent = 0.15 + 0.30
      - {kind: disc, center_m: [2.8, 2.7], radius_m: 0.45}
  - name: cone_2
    category: traffic cone
    phrase: orange traffic cone
    action: EXTEND
    mode: AROUND
    extent: small
    pose: {x_m: 4.3, y_m: 2.2}
    color_rgb: [255, 105, 20]
    parts: *cone
    keepout:
      - {kind: disc, center_m: [4.3, 2.2], radius_m: 0.45}
  - name: curtain
    category: curtain
    phrase: curtain hanging in the doorway
    action: REMOVE
    must_pass: true
    pose: {x_m: 6.0, y_m: 2.5}
    color_rgb: [125, 40, 60]
    parts:
      - {size_m: [0.03, 1.16, 1.95], z_m: 0.05}
  - name: cable
    category: floor cable
    phrase: black cable lying on the floor
    action: ADD
    pose: {x_m: 7.6, y_m: 2.5, yaw_deg: 80.0}
    color_rgb: [25, 25, 28]
    parts:
      - {size_m: [1.40, 0.03, 0.015]}
start: {x_m: 1.0, y_m: 2.5, yaw_deg: 0.0}
goal: {x_m: 9.0, y_m: 2.5, yaw_deg: 0.0}
static_map: {source: room, resolution_m: 0.05}
