#!/usr/bin/env bash
# Fault injection between two "hosts" made with a network namespace: a link
# degraded with tc netem (delay and loss), then cut, then restored.
#
#   host 1 (this namespace): sac-router, sacd "host1", plant P1 (session on host1)
#   host 2 (netns):          sacd "host2", plant P2 (session on host2)
#   link:                    veth pair 10.199.0.1 <-> 10.199.0.2
#
# Both plants run cp-1khz in real time through the router. Schedule (plant
# time): netem on host 2's end from 5 s to 9 s, the link down from 12 s to
# 12 s + SAC_CUT_S, then up. P1 must be untouched (success, no late actions);
# P2 shows what a degraded and then lost link does. Prints both plants'
# summaries and which daemons the router sees at the end.
#
# Needs root (ip netns, tc). Everything made here is removed on exit;
# processes are stopped by PID.
#
# Environment: SAC_BIN (default target/release), SAC_OUT (default
# out/faults), SAC_DELAY (netem delay, default 20ms), SAC_LOSS (default 2%),
# SAC_CUT_S (seconds the link is down, default 2), SAC_FAULTS=0 (the same run
# without any fault: the baseline to compare P1 with).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
bin="${SAC_BIN:-$root/target/release}"
out="${SAC_OUT:-$root/out/faults}"
delay="${SAC_DELAY:-20ms}"
loss="${SAC_LOSS:-2%}"
cut_s="${SAC_CUT_S:-2}"
faults="${SAC_FAULTS:-1}"
[ "$(id -u)" = 0 ] || { echo "netns-link.sh needs root (ip netns, tc)" >&2; exit 2; }
mkdir -p "$out"

h2="sacfault$$"
va="sfa$$"
vb="sfb$$"
port=17447
ep="tcp/10.199.0.1:$port"
ns="faults$$"
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  ip netns del "$h2" 2>/dev/null || true
  ip link del "$va" 2>/dev/null || true
}
trap cleanup EXIT

ip netns add "$h2"
ip link add "$va" type veth peer name "$vb"
ip link set "$vb" netns "$h2"
ip addr add 10.199.0.1/24 dev "$va"
ip link set "$va" up
ip -n "$h2" addr add 10.199.0.2/24 dev "$vb"
ip -n "$h2" link set "$vb" up
ip -n "$h2" link set lo up
in_h2() { ip netns exec "$h2" "$@"; }

export RUST_LOG="${RUST_LOG:-warn}"
"$bin/sac-router" -c "$root/deploy/zenohd.json5" -l "$ep" >"$out/router.log" 2>&1 &
pids+=($!)
for _ in $(seq 1 100); do (exec 3<>"/dev/tcp/10.199.0.1/$port") 2>/dev/null && break; sleep 0.1; done

mesh="$root/deploy/mesh/sacd.json5"
"$bin/sacd" --config "$mesh" --id host1 --namespace "$ns" --connect "$ep" >"$out/sacd-host1.log" 2>&1 &
pids+=($!)
in_h2 "$bin/sacd" --config "$mesh" --id host2 --namespace "$ns" --connect "$ep" >"$out/sacd-host2.log" 2>&1 &
pids+=($!)

plant_args=(--mode client --connect "$ep" --namespace "$ns" --case cp-1khz --run realtime
            --duration-s 20 --no-csv --no-plot --json --wait-s 20)
"$bin/sac-plant" "${plant_args[@]}" --server host1 >"$out/p1.json" 2>"$out/p1.log" &
p1=$!
pids+=($p1)
in_h2 "$bin/sac-plant" "${plant_args[@]}" --server host2 >"$out/p2.json" 2>"$out/p2.log" &
p2=$!
pids+=($p2)

# The plants start once both see their server; time the faults from then.
sleep 2
t0=$(date +%s.%N)
at() { sleep "$(echo "$1 - ($(date +%s.%N) - $t0)" | bc -l | sed 's/^-.*/0/')"; }
if [ "$faults" = 1 ]; then
  at 5
  if in_h2 tc qdisc add dev "$vb" root netem delay "$delay" loss "$loss" 2>/dev/null; then
    echo "[$(date +%T)] netem on host 2: delay $delay, loss $loss"
    at 9; echo "[$(date +%T)] netem off"
    in_h2 tc qdisc del dev "$vb" root
  else
    echo "[$(date +%T)] tc netem is not available in this kernel (no sch_netem): no degraded phase"
  fi
  at 12; echo "[$(date +%T)] link cut for $cut_s s"
  in_h2 ip link set "$vb" down
  at "$(echo "12 + $cut_s" | bc -l)"; echo "[$(date +%T)] link restored"
  in_h2 ip link set "$vb" up
else
  echo "no faults (baseline run)"
fi

set +e
wait "$p1"; c1=$?
wait "$p2"; c2=$?
set -e
echo "P1 (host 1, session on host1) exit $c1; P2 (host 2, session on host2) exit $c2"
for p in p1 p2; do
  python3 - "$out/$p.json" "$p" <<'PY' || cat "$out/$p.json"
import json, sys
s = json.load(open(sys.argv[1]))[0]
gaps = [round(f["gap_s"], 3) for f in s.get("failovers", [])]
print(f'{sys.argv[2]}: success={s["success"]} server={s["server"]} steps={s["steps"]} late={s["late"]} '
      f'partly_late={s["partly_late"]} errors={s["errors"]} failovers={len(gaps)} gaps_s={gaps} '
      f'rtt_p99_us={s["rtt_us"]["p99"]:.0f} cost={s["cost"]:.1f}')
for c in s["checks"]: print("   ", c)
PY
done
sleep 2
echo "servers the router sees after the faults:"
"$bin/sac" --mode client --connect "$ep" --namespace "$ns" servers 2>/dev/null || true
