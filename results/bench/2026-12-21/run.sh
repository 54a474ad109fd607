#!/usr/bin/env bash
# 2026-12-21: the three benchmarks on the code on which the speed targets were set (3234df2,
# "old") and on main ("new"), back to back, ABBA for bench_sensor, the background sweep paused
# (SIGSTOP) and nothing else running. Usage, from the repository root:
#   git worktree add ../pajax-old 3234df2
#   OLD=../pajax-old NEW=. OUT=results/bench/<date> bash results/bench/2026-12-21/run.sh
PY=${PY:-python}
OLD=${OLD:?worktree of 3234df2}; NEW=${NEW:-.}; OUT=$(realpath "${OUT:?output folder}")
mkdir -p "$OUT"
run() { # name dir args...
  local name=$1 dir=$2; shift 2
  echo "== $name $(date +%T) load $(cut -d' ' -f1 /proc/loadavg)" >> "$OUT/order.log"
  (cd "$dir" && /usr/bin/time -f "%e s" $PY -m "$@") > "$OUT/$name.txt" 2>&1
  echo "   done $(date +%T) $(tail -1 "$OUT/$name.txt")" >> "$OUT/order.log"
}
run sensor_old "$OLD" experiments.bench_sensor
run sensor_new "$NEW" experiments.bench_sensor --batch 1 32
run scoring_old "$OLD" experiments.bench_scoring
run scoring_new "$NEW" experiments.bench_scoring
run search_new "$NEW" experiments.bench_search
run search_old "$OLD" experiments.bench_search
run sensor_new2 "$NEW" experiments.bench_sensor --batch 32
run sensor_old2 "$OLD" experiments.bench_sensor
run profile_new "$NEW" experiments.bench_sensor --grids 100 --batch 1 32 --profile
echo ALLDONE >> "$OUT/order.log"
