# Override for the edge machine when the robot is another host:
#   docker compose -f deploy/docker-compose.yml -f deploy/compose.two-hosts.yaml --profile edge up -d
# zenoh-robot (the edge router's connect endpoint, and a name in the robot certificate) is
# mapped to $ROBOT_HOST (an IP address, from deploy/.env) in the edge router's /etc/hosts.
# Not for one host: there the compose network resolves zenoh-robot itself.
services:
  zenoh-edge:
    extra_hosts:
      - "zenoh-robot:${ROBOT_HOST:?set ROBOT_HOST (the robot's IP address) in deploy/.env}"
