# NavPatch configuration: every section is optional; unset fields keep SPEC.md's numbers.
# Load with `--config deploy/navpatch.example.yaml` or NAVPATCH_CONFIG=...; any field can also
# be set from the environment as NAVPATCH_<SECTION>__<FIELD>, which wins over this file.
robot_id: robot0            # keys are navpatch/<robot_id>/...

zenoh:
  mode: client              # peer | client | router
  connect: ["tcp/127.0.0.1:7447"]
  multicast_scouting: false

service:
  heartbeat_period_s: 1.0
  log_level: INFO

vlm:
  backend: scripted         # the real Qwen3-VL backend lands with its own issue
  backend_options: {script_path: out/demo/vlm_script.yaml}
  period_s: 5.0             # SPEC: 0.2 Hz
  confidence_threshold: 0.65

grounding:
  backend: scripted
  backend_options: {synthetic_seed: 0}

geometry:
  cluster_distance_m: 0.12
  q_min: 0.40

patches:
  strategy: navpatch        # frame-wise | quality-only | temporal-only | navpatch
  lifetime_s: 20.0

fusion:
  map_yaml: out/demo/static_map.yaml   # a Nav2 map_server map (YAML + PGM)
  inflation_radius_m: 0.05
  publish_rate_hz: 5.0
