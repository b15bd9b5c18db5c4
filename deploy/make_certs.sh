#!/usr/bin/env bash
# Certificates for the robot-to-edge TLS link (mutual TLS between the two Zenoh routers).
#
#   deploy/make_certs.sh [OUT_DIR] [ROBOT_HOST...]
#   deploy/make_certs.sh deploy/certs robot.lan 192.168.1.20     # OUT_DIR first, then the hosts
#
# Writes into OUT_DIR (default deploy/certs, git-ignored): ca.pem and ca.key (the deployment's
# CA; keep ca.key on the machine that issues, never copy it to the robot or the edge host),
# zenoh-robot.{pem,key} and zenoh-edge.{pem,key}, each signed by the CA and usable as server and
# client certificates. The common names are what the routers' access control matches
# ("zenoh-robot", "zenoh-edge"). The robot certificate's subject alternative names cover the
# compose host name zenoh-robot, localhost, 127.0.0.1 and every ROBOT_HOST given (a DNS name or
# an IP address the edge router connects to, the ROBOT_HOST of .env).
#
# The CA is made once (CA_DAYS, default 3650 days) and reused on every later run, so a rerun
# never breaks the certificates already on the other host. The routers' certificates last DAYS
# (default 365). Renewal: run it again with the same ROBOT_HOSTs before they expire (it always
# issues fresh router pairs from the kept CA), copy the new pairs to each host and restart the
# routers (`docker compose restart zenoh-robot`, `zenoh-edge`); `openssl x509 -enddate -noout
# -in OUT_DIR/zenoh-robot.pem` tells when. A new CA (delete ca.pem and ca.key) means new
# certificates on both hosts. For a real fleet, issue certificates from your own CA.
set -euo pipefail

OUT=${1:-$(dirname "$0")/certs}
shift || true
DAYS=${DAYS:-365}
CA_DAYS=${CA_DAYS:-3650}
mkdir -p "$OUT"
umask 077

if [[ -s $OUT/ca.pem && -s $OUT/ca.key ]]; then
  echo "reusing the CA in $OUT (ca.pem, ca.key)"
elif [[ -e $OUT/ca.pem || -e $OUT/ca.key ]]; then
  echo "make_certs: $OUT holds only one of ca.pem and ca.key; restore the other or remove both" >&2
  exit 2
else
  openssl req -x509 -newkey rsa:2048 -nodes -sha256 -days "$CA_DAYS" \
    -keyout "$OUT/ca.key" -out "$OUT/ca.pem" -subj "/CN=navpatch-deployment-ca" 2>/dev/null
fi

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
chmod 600 "$OUT"/*.key
echo "certificates in $OUT: ca.pem zenoh-robot.pem zenoh-edge.pem (+ keys; ca.key stays here)"
