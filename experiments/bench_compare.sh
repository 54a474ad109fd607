#!/usr/bin/env bash
# Old against new code, back to back on one machine: the benchmark scripts run from two
# checkouts (OLD and NEW) one after another, in the order of the chosen set; each output is
# kept in OUT (<name>.txt, last line the script's JSON figures) with the order, clock and
# load average in OUT/order.log. Pause background work first (nothing else running).
#
# Usage, from the repository root:
#   git worktree add ../pajax-old <old commit>
#   OLD=../pajax-old [NEW=.] OUT=results/bench/<date> bash experiments/bench_compare.sh [full|short]
#
# full:  nine processes (~25 min on 2 cores): bench_sensor on every grid in ABBA order,
#        bench_scoring and bench_search old and new, then a profile of the new code
#        (the set of results/bench/2026-12-21/).
# short: six processes (~10 min): bench_sensor at 25x25 and 100x100, B = 32, in ABBA order,
#        and bench_search old and new.
set -euo pipefail
PY=${PY:-python}
OLD=${OLD:?worktree of the old commit}; NEW=${NEW:-.}; OUT=${OUT:?output folder}
mkdir -p "$OUT"; OUT=$(realpath "$OUT")
SET=${1:-full}
run() { # name dir args...
  local name=$1 dir=$2; shift 2
  echo "== $name $(date +%T) load $(cut -d' ' -f1 /proc/loadavg) commit $(git -C "$dir" rev-parse --short HEAD)" \
    >> "$OUT/order.log"
  (cd "$dir" && /usr/bin/time -f "%e s" "$PY" -m "$@") > "$OUT/$name.txt" 2>&1
  echo "   done $(date +%T) $(tail -1 "$OUT/$name.txt")" >> "$OUT/order.log"
}
case "$SET" in
  full)
    run sensor_old "$OLD" experiments.bench_sensor
    run sensor_new "$NEW" experiments.bench_sensor --batch 1 32
    run scoring_old "$OLD" experiments.bench_scoring
    run scoring_new "$NEW" experiments.bench_scoring
    run search_new "$NEW" experiments.bench_search
    run search_old "$OLD" experiments.bench_search
    run sensor_new2 "$NEW" experiments.bench_sensor --batch 32
    run sensor_old2 "$OLD" experiments.bench_sensor
    run profile_new "$NEW" experiments.bench_sensor --grids 100 --batch 1 32 --profile
    ;;
  short)
    run sensor_old "$OLD" experiments.bench_sensor --grids 25 100 --batch 32
    run sensor_new "$NEW" experiments.bench_sensor --grids 25 100 --batch 32
    run search_new "$NEW" experiments.bench_search
    run search_old "$OLD" experiments.bench_search
    run sensor_new2 "$NEW" experiments.bench_sensor --grids 25 100 --batch 32
    run sensor_old2 "$OLD" experiments.bench_sensor --grids 25 100 --batch 32
    ;;
  *) echo "unknown set $SET (full or short)" >&2; exit 2 ;;
esac
echo ALLDONE >> "$OUT/order.log"
