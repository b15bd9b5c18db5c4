# NavPatch as containers: a Zenoh router per machine and one container per service.
#
#   cp deploy/.env.example deploy/.env                      # once: edit ROBOT_HOST and the rest
#   DASHSCOPE_API_KEY=... deploy/make_secrets.sh            # once: passwords, dictionaries, VLM key
#   deploy/make_certs.sh deploy/certs ROBOT_HOST            # once: CA (kept) and router certs
#   docker compose -f deploy/docker-compose.yml --profile robot up -d     # on the robot
#   docker compose -f deploy/docker-compose.yml -f deploy/compose.two-hosts.yaml \
#     --profile edge up -d                                  # on the GPU machine (ROBOT_HOST)
#   docker compose -f deploy/docker-compose.yml --profile robot --profile edge up   # one host
#   ... -f deploy/compose.no-gpu.yaml ...                   # grounding on the CPU, no GPU asked
#
# Profiles: robot = zenoh-robot + bridge, fusion, patches, geometry; edge = zenoh-edge + vlm,
# grounding. The two routers are linked over mutual TLS (edge -> tls/zenoh-robot:7448; on two
# machines compose.two-hosts.yaml maps zenoh-robot to $ROBOT_HOST in the edge router's
# /etc/hosts, and the robot certificate names zenoh-robot, so the TLS name check holds). Bridge
# networks carry no multicast, so every service connects to its router by an explicit endpoint,
# as its own Zenoh user; its password is a Docker secret read from a file at start (never an
# environment value, never in an image). The robot router also listens on 127.0.0.1:7447 of the
# host, for ROS 2 nodes (user ros) and sensor drivers (user sensors) outside compose.
# Every service has a healthcheck, and depends_on waits for its router to be healthy.
# The same services run without Docker: navpatch up --profile robot|edge --router-config ...
name: navpatch

x-logging: &logging
  driver: json-file
  options: {max-size: 10m, max-file: "3"}

x-navpatch: &navpatch
  restart: unless-stopped
  init: true
  read_only: true
  pull_policy: build          # navpatch/* images are built here, never pulled from a registry
  tmpfs: [/tmp]
  logging: *logging
  volumes:
    - ${NAVPATCH_CONFIG_FILE:-./navpatch.compose.yaml}:/etc/navpatch/navpatch.yaml:ro
    - ${NAVPATCH_DATA:-./example}:/data:ro
  # the service's own liveliness token, seen through its router with its own credentials
  healthcheck: &health
    test: ["CMD", "python", "/opt/navpatch/healthcheck.py"]
    interval: 30s
    timeout: 10s
    start_period: 60s
    retries: 3

x-robot-env: &robot-env
  NAVPATCH_CONFIG: /etc/navpatch/navpatch.yaml
  NAVPATCH_ROBOT_ID: ${NAVPATCH_ROBOT_ID:-robot0}
  NAVPATCH_ZENOH__MODE: client
  NAVPATCH_ZENOH__CONNECT: '["tcp/zenoh-robot:7447"]'

x-edge-env: &edge-env
  NAVPATCH_CONFIG: /etc/navpatch/navpatch.yaml
  NAVPATCH_ROBOT_ID: ${NAVPATCH_ROBOT_ID:-robot0}
  NAVPATCH_ZENOH__MODE: client
  NAVPATCH_ZENOH__CONNECT: '["tcp/zenoh-edge:7447"]'

x-router: &router
  image: eclipse/zenoh:1.10.2
  restart: unless-stopped
  init: true                  # zenohd as PID 1 ignores SIGTERM: tini forwards it
  entrypoint: ["/bin/sh", "/etc/zenoh/start-router.sh"]
  tmpfs: [/run/zenoh]
  logging: *logging
  # listening on tcp/7447 (0x1D17) in /proc/net/tcp, state 0A; the image has no zenoh client
  healthcheck:
    test: ["CMD-SHELL", "grep -q ':1D17 00000000:0000 0A' /proc/net/tcp"]
    interval: 10s
    timeout: 5s
    start_period: 10s
    retries: 3

services:
  zenoh-robot:
    <<: *router
    profiles: [robot]
    environment:
      ZENOH_CONFIG_TEMPLATE: /etc/zenoh/robot.json5
      ZENOH_PASSWORD_FILE: /run/secrets/zenoh_router_robot
    volumes:   # the CA's certificate and this router's own pair only (never ca.key)
      - ./zenoh/robot.json5:/etc/zenoh/robot.json5:ro
      - ./zenoh/start-router.sh:/etc/zenoh/start-router.sh:ro
      - ./certs/ca.pem:/etc/zenoh/certs/ca.pem:ro
      - ./certs/zenoh-robot.pem:/etc/zenoh/certs/zenoh-robot.pem:ro
      - ./certs/zenoh-robot.key:/etc/zenoh/certs/zenoh-robot.key:ro
    secrets:
      - source: zenoh_users_robot
        target: zenoh_users
      - zenoh_router_robot
    ports:
      - "7448:7448"             # the edge link (mutual TLS)
      - "127.0.0.1:7447:7447"   # ROS 2 nodes and sensor drivers on the robot itself

  zenoh-edge:
    <<: *router
    profiles: [edge]
    environment:
      ZENOH_CONFIG_TEMPLATE: /etc/zenoh/edge.json5
      ZENOH_PASSWORD_FILE: /run/secrets/zenoh_router_edge
    volumes:
      - ./zenoh/edge.json5:/etc/zenoh/edge.json5:ro
      - ./zenoh/start-router.sh:/etc/zenoh/start-router.sh:ro
      - ./certs/ca.pem:/etc/zenoh/certs/ca.pem:ro
      - ./certs/zenoh-edge.pem:/etc/zenoh/certs/zenoh-edge.pem:ro
      - ./certs/zenoh-edge.key:/etc/zenoh/certs/zenoh-edge.key:ro
    secrets:
      - source: zenoh_users_edge
        target: zenoh_users
      - zenoh_router_edge

  bridge:
    <<: *navpatch
    build: {context: .., dockerfile: deploy/docker/bridge.Dockerfile}
    image: navpatch/bridge:0.1.0
    profiles: [robot]
    command: ["python", "-m", "navpatch.services.bridge"]
    environment:
      <<: *robot-env
      NAVPATCH_ZENOH__USER: bridge
      NAVPATCH_ZENOH__PASSWORD_FILE: /run/secrets/zenoh_bridge
    secrets: [zenoh_bridge]
    depends_on: {zenoh-robot: {condition: service_healthy}}

  fusion:
    <<: *navpatch
    build: {context: .., dockerfile: deploy/docker/fusion.Dockerfile}
    image: navpatch/fusion:0.1.0
    profiles: [robot]
    command: ["python", "-m", "navpatch.services.fusion"]
    environment:
      <<: *robot-env
      NAVPATCH_ZENOH__USER: fusion
      NAVPATCH_ZENOH__PASSWORD_FILE: /run/secrets/zenoh_fusion
    secrets: [zenoh_fusion]
    depends_on: {zenoh-robot: {condition: service_healthy}}

  patches:
    <<: *navpatch
    build: {context: .., dockerfile: deploy/docker/patches.Dockerfile}
    image: navpatch/patches:0.1.0
    profiles: [robot]
    command: ["python", "-m", "navpatch.services.patches"]
    environment:
      <<: *robot-env
      NAVPATCH_ZENOH__USER: patches
      NAVPATCH_ZENOH__PASSWORD_FILE: /run/secrets/zenoh_patches
      NAVPATCH_PATCHES__SNAPSHOT_PATH: /state/patches.json
    volumes:   # /state is made in the image for uid 10001: a new volume copies its owner
      - ${NAVPATCH_CONFIG_FILE:-./navpatch.compose.yaml}:/etc/navpatch/navpatch.yaml:ro
      - patches-state:/state
    secrets: [zenoh_patches]
    depends_on: {zenoh-robot: {condition: service_healthy}}

  geometry:
    <<: *navpatch
    build: {context: .., dockerfile: deploy/docker/geometry.Dockerfile}
    image: navpatch/geometry:0.1.0
    profiles: [robot]
    command: ["python", "-m", "navpatch.services.geometry"]
    environment:
      <<: *robot-env
      NAVPATCH_ZENOH__USER: geometry
      NAVPATCH_ZENOH__PASSWORD_FILE: /run/secrets/zenoh_geometry
    secrets: [zenoh_geometry]
    depends_on: {zenoh-robot: {condition: service_healthy}}

  vlm:
    <<: *navpatch
    build: {context: .., dockerfile: deploy/docker/vlm.Dockerfile}
    image: navpatch/vlm:0.1.0
    profiles: [edge]
    command: ["python", "-m", "navpatch.services.vlm"]
    environment:
      <<: *edge-env
      NAVPATCH_ZENOH__USER: vlm
      NAVPATCH_ZENOH__PASSWORD_FILE: /run/secrets/zenoh_vlm
    secrets: [zenoh_vlm, vlm_api_key]   # the key: a file make_secrets.sh wrote
    depends_on: {zenoh-edge: {condition: service_healthy}}

  grounding:
    <<: *navpatch
    build: {context: .., dockerfile: deploy/docker/grounding.Dockerfile}
    image: navpatch/grounding:0.1.0
    profiles: [edge]
    # each replica (--scale grounding=N) is a worker named by its container's host name
    command: ["sh", "-c", "exec python -m navpatch.services.grounding --worker \"$$HOSTNAME\""]
    environment:
      <<: *edge-env
      NAVPATCH_ZENOH__USER: grounding
      NAVPATCH_ZENOH__PASSWORD_FILE: /run/secrets/zenoh_grounding
    volumes:
      - ${NAVPATCH_CONFIG_FILE:-./navpatch.compose.yaml}:/etc/navpatch/navpatch.yaml:ro
      - ${NAVPATCH_MODELS:-./models}:/models:ro
    secrets: [zenoh_grounding]
    depends_on: {zenoh-edge: {condition: service_healthy}}
    healthcheck:
      <<: *health
      start_period: 180s        # the models load first
    # One GPU, NAVPATCH_GPU (default 0). Every replica of --scale grounding=N gets this same
    # device: N replicas share one GPU. To spread workers over GPUs, run one project per GPU
    # (NAVPATCH_GPU=1 docker compose -p navpatch-gpu1 ... up grounding) or add services with
    # their own device_ids in an override file.
    deploy:
      resources:
        reservations:
          devices: [{driver: nvidia, device_ids: ["${NAVPATCH_GPU:-0}"], capabilities: [gpu]}]

volumes:
  patches-state: {}

secrets:
  zenoh_users_robot: {file: ./secrets/zenoh_users_robot.txt}
  zenoh_users_edge: {file: ./secrets/zenoh_users_edge.txt}
  zenoh_router_robot: {file: ./secrets/robot-router.password}
  zenoh_router_edge: {file: ./secrets/edge-router.password}
  zenoh_bridge: {file: ./secrets/bridge.password}
  zenoh_fusion: {file: ./secrets/fusion.password}
  zenoh_patches: {file: ./secrets/patches.password}
  zenoh_geometry: {file: ./secrets/geometry.password}
  zenoh_vlm: {file: ./secrets/vlm.password}
  zenoh_grounding: {file: ./secrets/grounding.password}
  vlm_api_key: {file: ./secrets/vlm_api_key.txt}
