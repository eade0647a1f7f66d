#!/usr/bin/env bash
# Makes a private CA and one certificate per role for deploy/secure/*.json5:
# ca.pem/ca.key, router.pem/.key (SAN localhost, 127.0.0.1 and any extra
# names given as arguments), sacd, plant, operator and modeler (CN = the ACL role).
# Writes into $SAC_CERTS (default deploy/secure/certs). Needs openssl.
#
#   deploy/secure/make-certs.sh                    # one machine
#   deploy/secure/make-certs.sh DNS:lab1 IP:10.0.0.2   # a router reachable as lab1
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="${SAC_CERTS:-$here/certs}"
days="${SAC_CERT_DAYS:-365}"
mkdir -p "$out"
cd "$out"
umask 077

san="DNS:localhost,IP:127.0.0.1"
for extra in "$@"; do san="$san,$extra"; done

openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days "$days" \
  -subj "/CN=sac-ca" -keyout ca.key -out ca.pem \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null

leaf() { # name, extended key usages, SAN (optional)
  local name="$1" eku="$2" alt="${3:-}"
  local ext="basicConstraints=CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=$eku"
  [ -n "$alt" ] && ext="$ext
subjectAltName=$alt"
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=$name" \
    -keyout "$name.key" -out "$name.csr" 2>/dev/null
  openssl x509 -req -in "$name.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -days "$days" \
    -extfile <(printf '%s\n' "$ext") -out "$name.pem" 2>/dev/null
  rm -f "$name.csr"
}
leaf router "serverAuth,clientAuth" "$san"
for role in sacd plant operator modeler; do leaf "$role" clientAuth; done
rm -f ca.srl
chmod 644 ./*.pem
echo "certificates in $out: $(ls "$out" | tr '\n' ' ')"
