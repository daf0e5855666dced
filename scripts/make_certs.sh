#!/usr/bin/env bash
# Test certificates for the TLS and mutual-TLS zenoh deployments (bridge/README.md, "Deployments"), and the
# shipped configuration templates (bridge/config/secure/*.json5) rendered with their paths.
#
#   bash scripts/make_certs.sh OUT_DIR [SAN ...]
#
# Writes into OUT_DIR (created; existing files are replaced):
#   ca.pem, ca.key                        a throw-away certificate authority (EC P-256, 30 days)
#   <role>.pem, <role>.key                one leaf per role, signed by it: router (server certificate; its
#                                         subjectAltName covers localhost, 127.0.0.1, ::1 and every SAN given,
#                                         e.g. IP:10.77.0.1 or DNS:router.lab), bridge and sim (client
#                                         certificates whose common names `preimpact-bridge` and
#                                         `preimpact-sim` are the subjects of the access-control policy),
#                                         intruder (a valid certificate of the same CA with any other name)
#   rogue-ca.pem, rogue.pem, rogue.key    a second, untrusted authority and a leaf it signed (CN
#                                         `preimpact-bridge`): what a client without a valid certificate holds
#   <template>.json5                      every bridge/config/secure template with @CERTS@ → OUT_DIR
#
# These are for tests and trials: the keys are unencrypted and the CA lives 30 days. A deployment issues its
# own certificates (same names and extensions) from its own CA.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
[ $# -ge 1 ] || { echo "usage: make_certs.sh OUT_DIR [SAN ...]" >&2; exit 1; }
OUT="$1"; shift
command -v openssl >/dev/null 2>&1 || { echo "make_certs: openssl not found (bash scripts/setup.sh installs it)" >&2; exit 1; }
mkdir -p "$OUT"
OUT="$(cd "$OUT" && pwd)"
san="DNS:localhost,IP:127.0.0.1,IP:::1"
for extra in "$@"; do
  case "$extra" in
    DNS:*|IP:*) san="$san,$extra" ;;
    *) echo "make_certs: SAN '$extra' must start with DNS: or IP:" >&2; exit 1 ;;
  esac
done
days=30
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

authority() {  # name cn
  openssl req -x509 -new -nodes -newkey ec -pkeyopt ec_paramgen_curve:P-256 -sha256 -days "$days" \
    -subj "/CN=$2" -keyout "$OUT/$1.key" -out "$OUT/$1.pem" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
}

leaf() {  # name cn ca usage san
  local ext="$tmp/$1.ext"
  {
    echo "basicConstraints=critical,CA:FALSE"
    echo "keyUsage=critical,digitalSignature"
    echo "extendedKeyUsage=$4"
    [ -n "$5" ] && echo "subjectAltName=$5"
  } > "$ext"
  openssl req -new -nodes -newkey ec -pkeyopt ec_paramgen_curve:P-256 -sha256 -subj "/CN=$2" \
    -keyout "$tmp/$1.key" -out "$tmp/$1.csr" 2>/dev/null
  # rustls reads PKCS#8 keys
  openssl pkcs8 -topk8 -nocrypt -in "$tmp/$1.key" -out "$OUT/$1.key"
  openssl x509 -req -in "$tmp/$1.csr" -CA "$OUT/$3.pem" -CAkey "$OUT/$3.key" -CAcreateserial \
    -CAserial "$tmp/$3.srl" -days "$days" -sha256 -extfile "$ext" -out "$OUT/$1.pem" 2>/dev/null
}

authority ca "preimpact test CA"
leaf router preimpact-router ca serverAuth "$san"
leaf bridge preimpact-bridge ca "clientAuth,serverAuth" "DNS:preimpact-bridge"
leaf sim preimpact-sim ca "clientAuth,serverAuth" "DNS:preimpact-sim"
leaf intruder preimpact-intruder ca "clientAuth,serverAuth" "DNS:preimpact-intruder"
authority rogue-ca "rogue CA"
leaf rogue preimpact-bridge rogue-ca "clientAuth,serverAuth" "DNS:preimpact-bridge"
rm -f "$OUT/rogue-ca.key"
chmod 600 "$OUT"/*.key

for template in "$ROOT"/bridge/config/secure/*.json5; do
  sed "s#@CERTS@#$OUT#g" "$template" > "$OUT/$(basename "$template")"
done
echo "make_certs: wrote $(ls "$OUT" | wc -l) files to $OUT (server SAN $san)"
