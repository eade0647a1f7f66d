#!/usr/bin/env bash
# Brings up a SAC deployment on one machine: a Zenoh router, sacd behind it,
# and one remote plant that swings a pendulum up through them. Prints the
# plant's summary and exits with its exit code (0 only if the case succeeds).
# Everything started here is stopped here, by PID.
#
# Environment (all optional):
#   SAC_PORT       router port (default 7447; the configs' value)
#   SAC_NAMESPACE  key namespace (default sac)
#   SAC_CASE       paper case the plant runs (default cp-1khz)
#   SAC_BIN        directory with sacd, sac-plant, sac-router (default target/release)
#   SAC_OUT        where the plant writes CSV and plot (default out/deploy)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/.." && pwd)"
port="${SAC_PORT:-7447}"
ns="${SAC_NAMESPACE:-sac}"
case="${SAC_CASE:-cp-1khz}"
bin="${SAC_BIN:-$root/target/release}"
out="${SAC_OUT:-$root/out/deploy}"
ep="tcp/127.0.0.1:$port"
mkdir -p "$out"

pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup EXIT

if command -v zenohd >/dev/null 2>&1; then
  zenohd -c "$here/zenohd.json5" -l "$ep" >"$out/router.log" 2>&1 &
else
  "$bin/sac-router" -c "$here/zenohd.json5" -l "$ep" >"$out/router.log" 2>&1 &
fi
pids+=($!)

# Wait until the router accepts connections (daemon and plant connect as clients).
for _ in $(seq 1 100); do
  if (exec 3<>"/dev/tcp/127.0.0.1/$port") 2>/dev/null; then break; fi
  sleep 0.1
done

"$bin/sacd" --config "$here/sacd.json5" --connect "$ep" --namespace "$ns" >"$out/sacd.log" 2>&1 &
pids+=($!)

# The plant waits for a server itself, so no sleep is needed here.
set +e
"$bin/sac-plant" --mode client --connect "$ep" --namespace "$ns" --case "$case" --out "$out" --wait-s 30
code=$?
set -e
echo "plant exited with $code; logs in $out"
exit "$code"
