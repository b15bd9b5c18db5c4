#!/usr/bin/env bash
# Test certificates for the robot-to-edge TLS link (mutual TLS between the two Zenoh routers).
#
#   deploy/make_certs.sh [OUT_DIR] [ROBOT_HOST...]
#
# Writes into OUT_DIR (default deploy/certs, git-ignored): ca.pem (+ ca.key, keep it off the
# robot), zenoh-robot.{pem,key} and zenoh-edge.{pem,key}, each signed by the CA, valid 30 days,
# usable as server and client certificates. The common names are what the routers' access
# control matches ("zenoh-robot", "zenoh-edge"). The robot certificate's subject alternative
# names cover the compose host name zenoh-robot, localhost, 127.0.0.1 and every ROBOT_HOST
# given (a DNS name or an IP address the edge router will connect to). For a real fleet, issue
# certificates from your own CA instead; these are for tests and trials.
set -euo pipefail

OUT=${1:-$(dirname "$0")/certs}
shift || true
DAYS=${DAYS:-30}
mkdir -p "$OUT"
umask 077

openssl req -x509 -newkey rsa:2048 -nodes -sha256 -days "$DAYS" \
  -keyout "$OUT/ca.key" -out "$OUT/ca.pem" -subj "/CN=navpatch-test-ca" 2>/dev/null

issue() {  # issue NAME SAN
  local name=$1 san=$2
  openssl req -newkey rsa:2048 -nodes -sha256 -keyout "$OUT/$name.key" -out "$OUT/$name.csr" \
    -subj "/CN=$name" 2>/dev/null
  printf '%s\n' "subjectAltName=$san" "basicConstraints=CA:FALSE" \
    "keyUsage=digitalSignature,keyEncipherment" "extendedKeyUsage=serverAuth,clientAuth" \
    > "$OUT/$name.ext"
  openssl x509 -req -sha256 -days "$DAYS" -in "$OUT/$name.csr" -CA "$OUT/ca.pem" \
    -CAkey "$OUT/ca.key" -CAcreateserial -out "$OUT/$name.pem" -extfile "$OUT/$name.ext" 2>/dev/null
  rm -f "$OUT/$name.csr" "$OUT/$name.ext"
}

robot_san="DNS:zenoh-robot,DNS:localhost,IP:127.0.0.1"
for host in "$@"; do
  if [[ $host =~ ^[0-9.]+$ || $host == *:* ]]; then robot_san+=",IP:$host"; else robot_san+=",DNS:$host"; fi
done
issue zenoh-robot "$robot_san"
issue zenoh-edge "DNS:zenoh-edge,DNS:localhost,IP:127.0.0.1"
rm -f "$OUT/ca.srl"
chmod 644 "$OUT"/*.pem
echo "certificates in $OUT: ca.pem zenoh-robot.pem zenoh-edge.pem (+ keys)"
