#!/usr/bin/env bash
# Runs every fuzz target (or those named as arguments) for a bounded time
# (FUZZ_SECONDS each, default 120)
# and prints executions and crashes per target. Needs a nightly toolchain and
# cargo-fuzz (`cargo install cargo-fuzz`). The corpus lives in fuzz/corpus/
# (kept in git; seeds are made from the protocol's own examples first);
# crashes land in fuzz/artifacts/<target>/. Built with -O (release, no debug
# assertions: one build of zenoh under coverage takes ~6 min on 2 cores).
set -euo pipefail
cd "$(dirname "$0")"
secs="${FUZZ_SECONDS:-120}"
targets=(state action requests replies daemon_request model_file batch)
[ "$#" -gt 0 ] && targets=("$@")
mkdir -p corpus
# Seeds: valid messages, so the fuzzer starts from the grammar.
for t in state action requests replies daemon_request model_file batch; do mkdir -p "corpus/$t"; done
cp ../examples/models/*.json5 corpus/model_file/
printf '{"seq":1,"t":0.0,"x":[3.0,0.0],"q":0}' > corpus/state/json
printf '{"version":3,"model":"cart-pendulum","preset":"paper-10hz","overrides":[{"key":"sac.t_calc","value":0.015625}],"client":"plant-7","lease_ms":5000,"action_format":"bincode"}' > corpus/requests/create
printf '\001{"update":{"overrides":[{"key":"sac.horizon","value":0.3}]}}' > corpus/requests/update
# daemon_request: a create, NUL, then states [q][n][t f64][n x f64] (3.0 = 00..08 40 LE).
x3='\x00\x00\x00\x00\x00\x00\x08\x40'; z8='\x00\x00\x00\x00\x00\x00\x00\x00'
printf '{"version":3,"model":"cart-pendulum-reduced","preset":"paper-1khz","overrides":[]}\x00\x00\x02'"$z8$x3$z8" > corpus/daemon_request/reduced
printf '{"version":3,"model":"bouncing-ball","overrides":[{"key":"sac.horizon","value":0.5}]}\x00\x00\x04'"$z8$z8$x3$z8$z8" > corpus/daemon_request/ball
printf '{"version":3,"model":"cart-pendulum","preset":"paper-10hz"}\x00\x00\x04'"$z8$x3$z8$x3$z8" > corpus/daemon_request/cp
printf '{"code":"not_owner","message":"m","seq":null,"field":null}' > corpus/replies/error
# batch: one entry, session "s1", a zero tag, a 3-byte payload.
printf '\x01\x00\x00\x00\x00\x00\x00\x00\x02\x00\x00\x00\x00\x00\x00\x00s1'"$z8$z8"'\x03\x00\x00\x00\x00\x00\x00\x00abc' > corpus/batch/one
echo "target           seconds        execs   crashes"
status=0
for t in "${targets[@]}"; do
  log="$(mktemp)"
  set +e
  cargo +nightly fuzz run -O "$t" "corpus/$t" -- -max_total_time="$secs" -max_len=4096 -print_final_stats=1 >"$log" 2>&1
  code=$?
  set -e
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo "?")
  crashes=$(ls "artifacts/$t" 2>/dev/null | wc -l)
  printf '%-16s %7s %12s %9s\n' "$t" "$secs" "$execs" "$crashes"
  if [ "$code" -ne 0 ]; then status=1; tail -30 "$log"; fi
  rm -f "$log"
done
exit "$status"
