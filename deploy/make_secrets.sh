#!/usr/bin/env bash
# Zenoh passwords for every service and router, the routers' user dictionaries and the VLM's
# API key, as the files docker compose mounts as secrets.
#
#   deploy/make_secrets.sh [OUT_DIR]
#   DASHSCOPE_API_KEY=... deploy/make_secrets.sh        # or VLM_API_KEY_FILE=path, or typed in
#
# Writes into OUT_DIR (default deploy/secrets, git-ignored): <user>.password for each user below
# (one random 32-hex-digit password each), the dictionaries the routers check credentials
# against (zenoh_users_robot.txt, zenoh_users_edge.txt: "user:password" lines) and
# vlm_api_key.txt. The key is taken from $VLM_API_KEY_FILE, else $DASHSCOPE_API_KEY, else read
# from the terminal without echo; with none of them (and no file yet) it writes an empty file
# and says so: the robot profile does not need it, the vlm service refuses to start on it.
# An existing password or key is kept, so running it again only adds what is missing.
#
# Modes: the folder 0700, the files 0644. docker compose bind-mounts a file secret as it is on
# the host (its uid, gid and mode options are ignored outside swarm), and the NavPatch images
# run as uid 10001, not the host user who owns the files: a 0600 file would be unreadable in
# the container. 0644 is acceptable because the 0700 folder keeps every other host user out
# (the engine, as root, resolves the mount source), and inside a container each file is seen
# only by the one service that names the secret. `navpatch up --secrets-dir OUT_DIR` reads the
# same files.
set -euo pipefail

OUT=${1:-$(dirname "$0")/secrets}
mkdir -p "$OUT"
chmod 0700 "$OUT"
umask 022

ROBOT_USERS=(geometry patches fusion bridge sensors monitor ros edge-router)
EDGE_USERS=(vlm grounding monitor robot-router)

write() {  # write FILE: stdin into FILE, 0644, replaced atomically
  local tmp
  tmp=$(mktemp "$1.XXXXXX")
  cat > "$tmp"
  chmod 0644 "$tmp"
  mv -f "$tmp" "$1"
}
password() {  # password USER: prints the user's password, making it first if needed
  local file="$OUT/$1.password"
  [[ -s $file ]] || openssl rand -hex 16 | write "$file"
  chmod 0644 "$file"
  cat "$file"
}
dictionary() {  # dictionary FILE USER...
  local file=$1 user; shift
  for user in "$@"; do printf '%s:%s\n' "$user" "$(password "$user")"; done | write "$file"
}
dictionary "$OUT/zenoh_users_robot.txt" "${ROBOT_USERS[@]}"
dictionary "$OUT/zenoh_users_edge.txt" "${EDGE_USERS[@]}"
password vlm > /dev/null; password grounding > /dev/null

key_file="$OUT/vlm_api_key.txt"
if [[ -n ${VLM_API_KEY_FILE:-} ]]; then
  tr -d '\r\n' < "$VLM_API_KEY_FILE" | write "$key_file"
elif [[ -n ${DASHSCOPE_API_KEY:-} ]]; then
  printf '%s' "$DASHSCOPE_API_KEY" | write "$key_file"
elif [[ ! -s $key_file ]]; then
  key=
  if [[ -t 0 ]]; then read -rsp "VLM API key (empty: none, the robot profile only): " key; echo; fi
  printf '%s' "$key" | write "$key_file"
  [[ -n $key ]] || echo "no VLM API key: $key_file is empty, the vlm service will not start" >&2
fi
chmod 0644 "$key_file"
echo "secrets in $OUT (never commit them, never bake them into an image)"
