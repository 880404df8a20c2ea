#!/usr/bin/env bash
# DAgger rounds at the oracle's chosen goal interval (k = 2), resumable (a finished step is
# skipped); every output lives under $COI_CACHE/dagger:
#   round r: `coi dagger` rolls out the acting network of round r-1 (round 1: the committed one)
#   with oracle goals at k = 2 on 10 fresh training-only seeds (offset 40 + 10 r), the expert
#   labelling every state; then π0 is distilled again (its guided policy at scale 2, φ frozen)
#   on the play data plus every round's states so far, those states learning the expert's
#   labels (25% of each batch) → k2-weights-r;
#   the last round's network is measured on the validation split's goal-reaching curve
#   (`k2-curve-r`) and on the 10 common training seeds (offset 40) with oracle goals at k = 2
#   (`k2-select-r`), where the committed network was measured the same way. To measure an
#   earlier round r, run the script with ROUNDS = r (its finished steps are skipped).
# Nothing here looks at the test split or the evaluation seeds.
#
#   training/dagger_k2.sh [ROUNDS]      (default 2; run from the repository root)
set -euo pipefail
rounds=${1:-2}
cache=${COI_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/coi}
root=$cache/dagger
bin=${COI_BIN:-target/release}
python=.venv/bin/python
mkdir -p "$root"
pi0=$root/pi0.safetensors
[ -f "$pi0" ] || git show 2914d8e:models/weights/policy_net.safetensors > "$pi0"

select_and_curve() { # weights suffix
  [ -f "$root/k2-curve-$2/goal_reaching.json" ] || (cd training && "../$python" -m coi_training.goal_reaching \
    --weights "$1" --split validation --starts 100 --deltas 2,4,6,8,10 --scales 1 --seed 0 \
    --out "$root/k2-curve-$2")
  "$bin/coi" dagger --out "$root/k2-select-$2" --weights-dir "$1" --methods oracle \
    --seeds 10 --offset 40 --steps 500 --every 2
}

weights=$PWD/models/weights
for r in $(seq 1 "$rounds"); do
  "$bin/coi" dagger --out "$root/k2-round-$r" --weights-dir "$weights" --methods oracle \
    --seeds 10 --offset $((40 + 10 * r)) --steps 500 --every 2
  data=()
  for k in $(seq 1 "$r"); do data+=("$root/k2-round-$k"); done
  next=$root/k2-weights-$r
  if [ ! -f "$next/policy_net.safetensors" ]; then
    "$bin/coi" train policy-net -- --init "$pi0" --freeze-goal-encoder --distill-guidance 2.0 \
      --dagger-labels --dagger-share 0.25 --dagger "${data[@]}" --steps 2500 --lr 2e-4 \
      --out "$cache/train/k2dagger-$r" --export "$next"
  fi
  # The acting network needs the instruction embeddings beside it (the weights folder's layout).
  cp -n models/weights/instruction_embeddings.* "$next/"
  weights=$next
done
select_and_curve "$weights" "$rounds"
