# NavPatch as containers: a Zenoh router per machine and one container per service.
#
#   deploy/make_secrets.sh && deploy/make_certs.sh          # once: passwords, dictionaries, certs
#   docker compose -f deploy/docker-compose.yml --profile robot up -d     # on the robot
#   docker compose -f deploy/docker-compose.yml --profile edge up -d      # on the GPU machine
#   docker compose -f deploy/docker-compose.yml --profile robot --profile edge up   # one host
#   docker compose -f deploy/docker-compose.yml --profile edge up -d --scale grounding=3
#
# Profiles: robot = zenoh-robot + bridge, fusion, patches, geometry; edge = zenoh-edge + vlm,
# grounding. The two routers are linked over mutual TLS (edge -> tls/zenoh-robot:7448; on two
# machines, point the edge router's connect endpoint at the robot's address and add it to the
# robot certificate: make_certs.sh OUT ROBOT_HOST). Bridge networks carry no multicast, so every
# service connects to its router by an explicit endpoint, as its own Zenoh user; its password is
# a Docker secret read from a file at start (never an environment value, never in an image).
# The same services run without Docker: navpatch up --profile robot|edge --router-config ...
name: navpatch

x-navpatch: &navpatch
  restart: unless-stopped
  init: true
  read_only: true
  tmpfs: [/tmp]
  volumes:
    - ${NAVPATCH_CONFIG_FILE:-./navpatch.compose.yaml}:/etc/navpatch/navpatch.yaml:ro
    - ${NAVPATCH_DATA:-./data}:/data:ro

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

services:
  zenoh-robot:
    image: eclipse/zenoh:1.10.2
    profiles: [robot]
    restart: unless-stopped
    entrypoint: ["/bin/sh", "/etc/zenoh/start-router.sh"]
    environment:
      ZENOH_CONFIG_TEMPLATE: /etc/zenoh/robot.json5
      ZENOH_PASSWORD_FILE: /run/secrets/zenoh_router_robot
    volumes:
      - ./zenoh/robot.json5:/etc/zenoh/robot.json5:ro
      - ./zenoh/start-router.sh:/etc/zenoh/start-router.sh:ro
      - ./certs:/etc/zenoh/certs:ro
    tmpfs: [/run/zenoh]
    secrets:
      - source: zenoh_users_robot
        target: zenoh_users
      - zenoh_router_robot
    ports: ["7448:7448"]   # the edge link (TLS); tcp/7447 stays inside the robot's network

  zenoh-edge:
    image: eclipse/zenoh:1.10.2
    profiles: [edge]
    restart: unless-stopped
    entrypoint: ["/bin/sh", "/etc/zenoh/start-router.sh"]
    environment:
      ZENOH_CONFIG_TEMPLATE: /etc/zenoh/edge.json5
      ZENOH_PASSWORD_FILE: /run/secrets/zenoh_router_edge
    volumes:
      - ./zenoh/edge.json5:/etc/zenoh/edge.json5:ro
      - ./zenoh/start-router.sh:/etc/zenoh/start-router.sh:ro
      - ./certs:/etc/zenoh/certs:ro
    tmpfs: [/run/zenoh]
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
    depends_on: [zenoh-robot]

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
    depends_on: [zenoh-robot]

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
    volumes:
      - ${NAVPATCH_CONFIG_FILE:-./navpatch.compose.yaml}:/etc/navpatch/navpatch.yaml:ro
      - patches-state:/state
    secrets: [zenoh_patches]
    depends_on: [zenoh-robot]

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
    depends_on: [zenoh-robot]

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
    secrets: [zenoh_vlm, vlm_api_key]
    depends_on: [zenoh-edge]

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
    depends_on: [zenoh-edge]
    deploy:
      resources:
        reservations:
          devices: [{driver: nvidia, count: 1, capabilities: [gpu]}]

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
  vlm_api_key: {environment: DASHSCOPE_API_KEY}
