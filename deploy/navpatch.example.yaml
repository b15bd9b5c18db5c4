# NavPatch configuration: every section is optional; unset fields keep the method's numbers
# (docs/method.md).
# Load with `--config deploy/navpatch.example.yaml` or NAVPATCH_CONFIG=... from the repository
# root (paths are relative to the working folder; deploy/example/ holds the synthetic scenario's
# map and VLM script, seed 0, as `navpatch replay --synthetic` writes them); any field can also
# be set from the environment as NAVPATCH_<SECTION>__<FIELD>, which wins over this file.
robot_id: robot0            # keys are navpatch/<robot_id>/...

zenoh:
  mode: client              # peer | client | router
  connect: ["tcp/127.0.0.1:7447"]
  multicast_scouting: false
  # user: fusion            # a router with usrpwd (deploy/zenoh/*.json5): this service's user;
  # password_file: deploy/secrets/fusion.password   # or $NAVPATCH_ZENOH_PASSWORD; never here

service:
  heartbeat_period_s: 1.0
  log_level: INFO

vlm:
  backend: scripted         # scripted | sim | openai (Qwen3-VL or any OpenAI-compatible server)
  backend_options: {script_path: deploy/example/vlm_script.yaml}   # the synthetic scenario's
  # backend: openai         # DashScope by default; the key from $DASHSCOPE_API_KEY, never here
  # backend_options:
  #   base_url: https://dashscope-intl.aliyuncs.com/compatible-mode/v1   # or vLLM/Ollama .../v1
  #   model: qwen3-vl-flash
  #   api_key_env: DASHSCOPE_API_KEY     # null for a server without keys; or api_key_file: PATH
  #   response_format: json_schema       # json_object where the server has no json_schema
  #   extra_body: {enable_thinking: false}
  #   timeout_s: 4.0                     # whole-answer budget, one retry included
  #   prompt_version: navpatch_v2
  period_s: 5.0             # SPEC: 0.2 Hz
  confidence_threshold: 0.65
  policy:                   # ours: holds whatever the model answers
    removable_categories: [curtain, strip curtain, tall grass, bead curtain, hanging cloth]
    denied_add_categories: []
    denied_extend_categories: []

grounding:
  backend: scripted
  backend_options: {synthetic_seed: 0}
  worker_timeout_s: 2.5     # several workers (--worker ID): a silent peer is skipped after this

geometry:
  cluster_distance_m: 0.12
  q_min: 0.40

patches:
  strategy: navpatch        # frame-wise | quality-only | temporal-only | navpatch
  lifetime_s: 20.0
  # snapshot_path: out/state/patches.json   # survive a restart with instances and patches

fusion:
  map_yaml: deploy/example/static_map.yaml   # a Nav2 map_server map (YAML + PGM)
  inflation_radius_m: 0.05
  publish_rate_hz: 5.0
  patch_silence_s: 2.0      # fail-safe: sensor time without patch sets -> REMOVE dropped
  patch_heartbeat_timeout_s: 2.0   # and wall time without the patch service's heartbeat

bridge:
  output_frame_id: map
  ros:                      # ROS 2 over Zenoh: rmw_zenoh or zenoh-bridge-ros2dds, no ROS install
    enabled: true
    key_format: rmw_zenoh   # rmw_zenoh | ros2dds
    domain_id: 0            # ROS_DOMAIN_ID (rmw_zenoh keys)
    type_hash: rihs01       # rihs01 (Jazzy and later) | none (Humble: TypeHashNotSupported)
    update_repeat_s: 1.0    # re-send the cumulative costmap update (StaticLayer loses some); 0: off
    namespace: ""           # ros2dds: the bridge's --namespace key prefix
    node_name: navpatch_bridge
    topics:
      costmap: /navpatch/costmap                 # nav_msgs/OccupancyGrid, transient-local
      costmap_updates: /navpatch/costmap_updates # map_msgs/OccupancyGridUpdate
      keepout_mask: /navpatch/keepout_mask
      filter_info: /navpatch/costmap_filter_info
    updates: true
    full_grid_period_s: 5.0
    keepout: false          # true: keepout mask (ADD/EXTEND cells) + CostmapFilterInfo
    ingest:                 # the robot's sensor topics -> the pipeline's sensor keys
      enabled: false
      pose_source: tf       # tf (map -> base_link) | odometry
      base_frame: base_link
      map_frame: map
      topics:
        pointcloud: /points
        image: /camera/color/image_raw
        compressed_image: null
        depth: /camera/aligned_depth_to_color/image_raw
        camera_info: /camera/color/camera_info
        tf: /tf
        tf_static: /tf_static
        odometry: /odom
