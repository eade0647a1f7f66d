#!/usr/bin/env bash
# Instructions per SAC step and per bare rollout, for every model of the step
# bench, counted by valgrind's callgrind: the same in every run of a build, so
# two builds compare on a machine whose timings drift (no hardware counters).
#
#   bench/count-step-work.sh [WORK_BINARY [OTHER_WORK_BINARY]]
#
# WORK_BINARY defaults to this build's target/release/examples/work (build it
# with `cargo build --release -p sac-cases --example work`); with a second
# binary (the same example built against another commit's core) the table has
# both and the change. Needs valgrind (Debian: apt install valgrind); takes a
# few minutes per binary. Models: $MODELS, default all thirteen.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
a=${1:-$here/target/release/examples/work}
b=${2:-}
models=${MODELS:-"cp-10hz cp-1khz cp-740 pendubot acrobot diff-drive ball-up ball-down ball-wavy slip slip-ls5 walker walker-ls5"}
command -v valgrind >/dev/null || { echo "count-step-work: valgrind is not installed" >&2; exit 1; }
for bin in "$a" $b; do
  [ -x "$bin" ] || { echo "count-step-work: no executable $bin" >&2; exit 1; }
done
# Instructions inside work::run, per state.
count() {
  local out n ir
  out=$(valgrind --tool=callgrind --toggle-collect='work::run' --callgrind-out-file=/dev/null "$1" "$2" "$3" 2>&1)
  n=$(awk -v m="$2" '$1 == m { print $3 }' <<<"$out")
  ir=$(sed -n 's/.*Collected : \([0-9]*\).*/\1/p' <<<"$out")
  awk -v ir="$ir" -v n="$n" 'BEGIN { printf "%.0f", ir / n }'
}
if [ -z "$b" ]; then
  printf '%-11s %12s %12s %7s\n' model "Ir/step" "Ir/rollout" ratio
else
  printf '%-11s %12s %12s %7s %12s %12s %7s %8s\n' model "A Ir/step" "Ir/rollout" ratio "B Ir/step" "Ir/rollout" ratio "step B/A"
fi
for m in $models; do
  s=$(count "$a" "$m" step); r=$(count "$a" "$m" rollout)
  if [ -z "$b" ]; then
    awk -v m="$m" -v s="$s" -v r="$r" 'BEGIN { printf "%-11s %12d %12d %7.2f\n", m, s, r, s / r }'
  else
    s2=$(count "$b" "$m" step); r2=$(count "$b" "$m" rollout)
    awk -v m="$m" -v s="$s" -v r="$r" -v s2="$s2" -v r2="$r2" \
      'BEGIN { printf "%-11s %12d %12d %7.2f %12d %12d %7.2f %+7.1f%%\n", m, s, r, s / r, s2, r2, s2 / r2, 100 * (s2 / s - 1) }'
  fi
done
