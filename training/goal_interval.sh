#!/usr/bin/env bash
# Each goal producer's interval k (a new goal every k frames) and the `coi` goal path, chosen on
# training seeds with synchronous goals, as `coi eval` runs them; resumable (a finished cell is
# kept). Candidates k ∈ {10, 6, 4, 2}: the PolicyNet reaches goals 2–10 frames ahead. Rule, fixed
# before the runs: the largest mean share of the expert's units over the five tasks (20 seeds of
# the DAgger range from offset 40, 500 steps), then the goal path at `coi`'s k by the same rule.
#   training/goal_interval.sh
# Needs target/release/coi (cargo build --release) and the committed weights; writes
# docs/results/goal_interval.{md,json} and the Goal Generator card's closed-loop choice.
set -euo pipefail
cd "$(dirname "$0")/.."
py=.venv/bin/python
cache=${COI_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/coi}
runs=$cache/select-sync
seeds=(--seeds 20 --offset 40 --steps 500 --synchronous)
for k in 10 6 4 2; do
  methods=coi,text-prior,memory
  [ "$k" = 10 ] && methods=expert,$methods
  target/release/coi dagger --out "$runs/k$k" --methods "$methods" --every "$k" "${seeds[@]}"
done
(cd training && ../$py -m coi_training.select_every --methods coi,text-prior,memory --expert "$runs/k10" \
  --out ../docs/results/goal_interval 10="$runs/k10" 6="$runs/k6" 4="$runs/k4" 2="$runs/k2")
k=$($py -c "import json,sys; print(json.load(open(sys.argv[1]))['coi']['chosen'])" docs/results/goal_interval.json)
target/release/coi dagger --out "$runs/k$k" --methods expert,coi-identity,coi-goal-generator --every "$k" "${seeds[@]}"
(cd training && ../$py -m coi_training.goal_generator_report closed-loop --rollouts "$runs/k$k" \
  --command "coi dagger --out <dir> --methods expert,coi-identity,coi-goal-generator --every $k ${seeds[*]}")
