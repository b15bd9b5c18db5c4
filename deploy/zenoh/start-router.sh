#!/bin/sh
# Entry point of the Zenoh router containers: renders the router's configuration with its own
# password, read from a Docker secret, into a private file on a tmpfs, then runs zenohd on it.
# So the password is in no image layer, no command line (ps) and no log line.
#
#   ZENOH_CONFIG_TEMPLATE  the router's JSON5 (robot.json5 or edge.json5), holding @ZENOH_PASSWORD@
#   ZENOH_PASSWORD_FILE    the secret file with this router's password
#   ZENOH_RENDERED         where to write the rendered configuration (on a tmpfs)
set -eu
: "${ZENOH_CONFIG_TEMPLATE:?}" "${ZENOH_PASSWORD_FILE:?}"
out=${ZENOH_RENDERED:-/run/zenoh/config.json5}
password=$(tr -d '\r\n' < "$ZENOH_PASSWORD_FILE")
case $password in
  ''|*[!A-Za-z0-9._-]*) echo "start-router: the password must be [A-Za-z0-9._-]+" >&2; exit 2 ;;
esac
umask 077
mkdir -p "$(dirname "$out")"
sed "s|@ZENOH_PASSWORD@|$password|" "$ZENOH_CONFIG_TEMPLATE" > "$out"
unset password
exec zenohd -c "$out"
