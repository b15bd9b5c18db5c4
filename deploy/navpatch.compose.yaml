# The services' configuration inside the containers of docker-compose.yml (mounted at
# /etc/navpatch/navpatch.yaml; choose another with NAVPATCH_CONFIG_FILE). The Zenoh endpoint,
# user and password file of each service come from the compose file's environment; no secret
# is written here: the VLM's API key is the Docker secret vlm_api_key (the file
# deploy/secrets/vlm_api_key.txt that make_secrets.sh writes), read from its file at start.
robot_id: robot0

service:
  heartbeat_period_s: 1.0
  log_level: INFO

vlm:
  backend: openai
  backend_options:
    api_key_file: /run/secrets/vlm_api_key
    timeout_s: 4.0

grounding:
  backend: gdino_sam2
  backend_options:
    model_dir: /models          # grounding-dino-tiny/ and sam2.1-hiera-tiny/ (see gpu_check.sh)
    device: cuda

patches:
  strategy: navpatch            # snapshot_path comes from the compose file (its volume)

fusion:
  map_yaml: /data/static_map.yaml  # a Nav2 map_server map (YAML + PGM) in NAVPATCH_DATA
                                   # (default deploy/example: the synthetic scenario's map)
  patch_heartbeat_timeout_s: 2.0
