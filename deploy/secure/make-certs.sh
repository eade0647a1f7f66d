#!/usr/bin/env bash
# A private CA and one certificate per identity of the secured mesh
# (deploy/secure/router.json5). Needs openssl.
#
#   make-certs.sh init [SAN...]         the CA, and router, sacd, operator and modeler
#   make-certs.sh plant NAME...         one certificate per plant (CN = NAME)
#   make-certs.sh router FOLDER SAN...  another router's certificate (CN router)
#
# Each identity gets a folder of its own holding ca.pem (the CA certificate),
# cert.pem and key.pem: run each process from its folder (Zenoh resolves TLS
# paths against the working directory) and copy only that folder to the host
# that runs it. The CA's key stays in ca/ and nowhere else. Nothing is ever
# replaced: init refuses when a CA exists, plant and router when the folder
# exists (delete it by hand to re-issue).
#
# Where: --dir DIR, else $SAC_CERTS, else ${XDG_CONFIG_HOME:-~/.config}/sac/certs
# (outside the checkout). Validity: $SAC_CERT_DAYS days (default 365).
# The router's certificate always names localhost and 127.0.0.1; add the
# names clients reach it by, e.g. `init DNS:lab1 IP:10.0.0.2`.
set -euo pipefail
# Private from the first file and folder on.
umask 077

die() { echo "make-certs.sh: $*" >&2; exit 2; }
usage() { sed -n '2,20p' "$0" | sed 's/^# \{0,1\}//' >&2; exit 2; }

dir="${SAC_CERTS:-${XDG_CONFIG_HOME:-$HOME/.config}/sac/certs}"
if [ "${1:-}" = "--dir" ]; then
  [ $# -ge 2 ] || usage
  dir="$2"
  shift 2
fi
[ $# -ge 1 ] || usage
cmd="$1"
shift
days="${SAC_CERT_DAYS:-365}"
command -v openssl >/dev/null || die "needs openssl"

ca="$dir/ca"

# leaf FOLDER CN EKU [SAN]: a key and a certificate signed by the CA.
leaf() {
  local folder="$1" cn="$2" eku="$3" alt="${4:-}"
  local out="$dir/$folder"
  [ -e "$out" ] && die "$out exists; delete it to re-issue $folder"
  mkdir -p "$out"
  local ext="basicConstraints=CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=$eku"
  [ -n "$alt" ] && ext="$ext
subjectAltName=$alt"
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=$cn" \
    -keyout "$out/key.pem" -out "$out/cert.csr" 2>/dev/null
  openssl x509 -req -in "$out/cert.csr" -CA "$ca/ca.pem" -CAkey "$ca/ca.key" -CAcreateserial \
    -CAserial "$ca/ca.srl" -days "$days" -extfile <(printf '%s\n' "$ext") -out "$out/cert.pem" 2>/dev/null
  rm -f "$out/cert.csr"
  cp "$ca/ca.pem" "$out/ca.pem"
  chmod 644 "$out/cert.pem" "$out/ca.pem"
  echo "  $out: CN=$cn"
}

need_ca() { [ -f "$ca/ca.key" ] || die "no CA in $ca: run 'make-certs.sh init' first"; }

san() {
  local s="DNS:localhost,IP:127.0.0.1"
  for extra in "$@"; do s="$s,$extra"; done
  echo "$s"
}

case "$cmd" in
  init)
    [ -e "$ca/ca.key" ] && die "a CA already exists in $ca: refusing to replace it (and every certificate it signed). Issue more with 'plant' or 'router'; delete $ca by hand to start over"
    mkdir -p "$ca"
    openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days "$days" \
      -subj "/CN=sac-ca" -keyout "$ca/ca.key" -out "$ca/ca.pem" \
      -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
    chmod 644 "$ca/ca.pem"
    echo "CA in $ca (its key: keep it there, or offline)"
    leaf router router "serverAuth,clientAuth" "$(san "$@")"
    for role in sacd operator modeler; do leaf "$role" "$role" clientAuth; done
    ;;
  plant)
    [ $# -ge 1 ] || die "plant needs at least one NAME"
    need_ca
    for name in "$@"; do
      [[ "$name" =~ ^[A-Za-z0-9-]{1,24}$ ]] || die "plant name '$name': use 1 to 24 of A-Z a-z 0-9 -"
      case "$name" in ca|sacd|router|operator|modeler) die "'$name' is a role, not a plant";; esac
      leaf "$name" "$name" clientAuth
    done
    ;;
  router)
    [ $# -ge 1 ] || die "router needs a FOLDER"
    need_ca
    folder="$1"
    shift
    leaf "$folder" router "serverAuth,clientAuth" "$(san "$@")"
    ;;
  *) usage ;;
esac
