#!/usr/bin/env bash
# DAgger rounds for the PolicyNet, resumable (a finished step is skipped):
#   round r: `coi dagger` rolls out π_{r-1} (oracle goals and no goal) on 10 fresh
#   training-only seeds, the expert labelling every state; π_r is π_{r-1} fine-tuned on the
#   play data plus all labelled states so far (φ frozen); the validation split's
#   goal-reaching curve measures π_r. Rounds' outputs live under $COI_CACHE/dagger.
#
#   training/dagger_rounds.sh [ROUNDS]      (default 3; run from the repository root)
set -euo pipefail
rounds=${1:-3}
cache=${COI_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/coi}
root=$cache/dagger
python=.venv/bin/python
mkdir -p "$root"
curve() { # weights out
  [ -f "$2/goal_reaching.json" ] || (cd training && "../$python" -m coi_training.goal_reaching --weights "$1" \
    --split validation --starts 100 --deltas 2,4,6,8,10 --scales 1,2 --seed 0 --out "$2")
}
weights=$PWD/models/weights
curve "$weights" "$root/curve-0"
for r in $(seq 1 "$rounds"); do
  target/release/coi dagger --out "$root/round-$r" --weights-dir "$weights" \
    --seeds 10 --offset $(((r - 1) * 10)) --steps 500
  data=()
  for k in $(seq 1 "$r"); do data+=("$root/round-$k"); done
  next=$root/weights-$r
  [ -f "$next/policy_net.safetensors" ] || (cd training && "../$python" -m coi_training.train_policy \
    --out "$cache/train/dagger-$r" --export "$next" --init "$weights/policy_net.safetensors" \
    --freeze-goal-encoder --steps 2500 --lr 2e-4 --dagger "${data[@]}")
  curve "$next" "$root/curve-$r"
  weights=$next
done
# The last policy's own closed-loop units on fresh training seeds (labelled too, unused).
target/release/coi dagger --out "$root/round-$((rounds + 1))" --weights-dir "$weights" \
  --seeds 10 --offset $((rounds * 10)) --steps 500
