#!/usr/bin/env bash
# The calibration study of docs/calibration.md: short evolutions of each candidate model, side by side with the
# model before the study, measured together on one machine.
#
#   scripts/calibration_study.sh STUDY_DIR [ARM,...]      # default arms: all of docs/calibration.md's table
#
# The candidates are switches of a study-only patch (docs/calibration/candidates.patch) on commit f298e5d, the
# model before the study: a worktree of that commit with the patch applied is built under STUDY_DIR/src, and
# each arm runs there with ROVER_CANDIDATE=<arm> (comma-separated switches: force, linear, ackermann, crab,
# lagshort, dpc2; "baseline" = no switch) and its own numba cache. Every arm gets seeds 1..3 x 50 generations
# at the paper's population and trials (100 x 10 x 3000 cycles), one worker each, two runs at a time; the runs
# go to STUDY_DIR/runs/<arm>/seed_NN (a "," in an arm's name becomes "+"). Re-running skips finished runs.
# Then: .venv/bin/python scripts/calibration_summary.py STUDY_DIR/runs
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
study=${1:?usage: scripts/calibration_study.sh STUDY_DIR [ARM,...]}
arms=${2:-baseline force linear ackermann crab lagshort dpc2 force,linear}
arms=${arms//;/ }
mkdir -p "$study"
study=$(cd "$study" && pwd)
if [ ! -d "$study/src" ]; then
  git worktree add --detach "$study/src" f298e5d >/dev/null
  git -C "$study/src" apply "$root/docs/calibration/candidates.patch"
fi
py=${PYTHON:-$root/.venv/bin/python}
jobs=()
for seed in 1 2 3; do for arm in $arms; do jobs+=("$arm $seed"); done; done
run_one() {
  local arm=$1 seed=$2 name=${1//,/+}
  local cand=$arm; [ "$arm" = baseline ] && cand=""
  local out="$study/runs/$name/seed_$(printf %02d "$seed")"
  if [ -f "$out/generations.csv" ] && [ "$(($(wc -l < "$out/generations.csv") - 1))" -ge 50 ]; then return 0; fi
  mkdir -p "$study/runs/$name"
  (cd "$study/src" && ROVER_CANDIDATE=$cand NUMBA_CACHE_DIR="$study/numba-cache/$name" PYTHONPATH="$study/src" \
    "$py" -c "from ga_host.cli.main import main; main()" evolve --out "$out" --force --generations 50 \
    --workers 1 --seed "$seed" --progress log > "$out.log" 2>&1)
  echo "$name seed $seed done $(date -u +%T)"
}
export -f run_one
export study py
printf '%s\n' "${jobs[@]}" | xargs -P 2 -L 1 bash -c 'run_one "$0" "$1"'
