#!/bin/sh
# Entry point of the Zenoh router containers (eclipse/zenoh: Alpine, busybox sh, the binary at
# /zenohd, not on PATH): renders the router's configuration with its own password, read from a
# Docker secret, into a private file on a tmpfs, then execs zenohd on it (PID 1 under compose's
# `init: true`, so SIGTERM reaches it through tini and `docker stop` is quick).
# The password is in no image layer, on no command line (awk reads it from the secret file, so
# `ps` shows only file names) and in no log line: zenohd logs its whole initial configuration,
# usrpwd password included, at INFO under the target `zenohd`, so that target is kept at WARN
# whatever RUST_LOG says (the image sets RUST_LOG=info).
#
#   ZENOH_CONFIG_TEMPLATE  the router's JSON5 (robot.json5 or edge.json5), holding @ZENOH_PASSWORD@
#   ZENOH_PASSWORD_FILE    the secret file with this router's password
#   ZENOH_RENDERED         where to write the rendered configuration (default on a tmpfs)
#   ZENOHD                 the zenohd binary (default /zenohd, the image's; the tests set it)
set -eu
: "${ZENOH_CONFIG_TEMPLATE:?}" "${ZENOH_PASSWORD_FILE:?}"
out=${ZENOH_RENDERED:-/run/zenoh/config.json5}
zenohd=${ZENOHD:-/zenohd}
# one line of [A-Za-z0-9._-] (make_secrets.sh writes 32 hex digits): safe inside a JSON5 string
# and as awk's replacement text (no "&", no "\")
if ! awk 'END { exit !(NR == 1 && ok) } { ok = ($0 ~ /^[A-Za-z0-9._-]+$/) }' \
    "$ZENOH_PASSWORD_FILE"; then
  echo "start-router: $ZENOH_PASSWORD_FILE must hold one line of [A-Za-z0-9._-]+" >&2
  exit 2
fi
umask 077
mkdir -p "$(dirname "$out")"
awk 'NR == FNR { sub(/\r$/, ""); password = $0; next }
     { gsub(/@ZENOH_PASSWORD@/, password); print }' \
  "$ZENOH_PASSWORD_FILE" "$ZENOH_CONFIG_TEMPLATE" > "$out"
if grep -q '@ZENOH_PASSWORD@' "$out"; then
  echo "start-router: the password placeholder is still in $out" >&2
  exit 2
fi
RUST_LOG="${RUST_LOG:-info},zenohd=warn"
export RUST_LOG
exec "$zenohd" -c "$out"
