#!/usr/bin/env bash
# Zenoh passwords for every service and router, and the routers' user dictionaries.
#
#   deploy/make_secrets.sh [OUT_DIR]
#
# Writes into OUT_DIR (default deploy/secrets, git-ignored, mode 600): <user>.password for each
# user below (one random 32-hex-digit password each), and the dictionaries the routers check
# credentials against: zenoh_users_robot.txt and zenoh_users_edge.txt ("user:password" lines).
# An existing password is kept, so running it again only adds what is missing. docker compose
# mounts these files as secrets; `navpatch up --secrets-dir OUT_DIR` reads them from here.
set -euo pipefail

OUT=${1:-$(dirname "$0")/secrets}
mkdir -p "$OUT"
chmod 700 "$OUT"
umask 077

ROBOT_USERS=(geometry patches fusion bridge sensors monitor ros edge-router)
EDGE_USERS=(vlm grounding monitor robot-router)

password() {  # password USER: prints the user's password, making it first if needed
  local file="$OUT/$1.password"
  [[ -s $file ]] || openssl rand -hex 16 > "$file"
  cat "$file"
}
dictionary() {  # dictionary FILE USER...
  local file=$1; shift
  : > "$file"
  for user in "$@"; do printf '%s:%s\n' "$user" "$(password "$user")" >> "$file"; done
}
dictionary "$OUT/zenoh_users_robot.txt" "${ROBOT_USERS[@]}"
dictionary "$OUT/zenoh_users_edge.txt" "${EDGE_USERS[@]}"
password vlm > /dev/null; password grounding > /dev/null
echo "secrets in $OUT (never commit them, never bake them into an image)"
