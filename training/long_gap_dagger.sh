#!/usr/bin/env bash
# DAgger at the goal gap the curve misses (issue 8; training seeds and the validation split only;
# resumable: a finished step is skipped; outputs under $COI_CACHE/dagger):
#   1. rollouts of the committed network with oracle goals at k = 10 (a goal up to 10 frames
#      ahead held for 10 frames, the horizon of the curve's Δ = 10) on fresh training seeds
#      (the five tasks, offset 130), the expert labelling every state;
#   2. the committed network fine-tuned on the play data (KL to its own logits, φ frozen, the
#      lava loss at 3 as committed) plus those states learning the expert's labels;
#   3. the candidate's validation curve; the rule fixed before it runs: adopt only with a
#      higher Δ = 10 and a mean not lower, then by the common training seeds (offset 40, k = 2).
#
#   training/long_gap_dagger.sh          (run from the repository root)
set -euo pipefail
cache=${COI_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/coi}
root=$cache/dagger
bin=${COI_BIN:-target/release}
python=.venv/bin/python
mkdir -p "$root"

"$bin/coi" dagger --out "$root/k10-committed" --weights-dir models/weights --methods oracle \
  --seeds 10 --offset 130 --steps 500 --every 10

next=$root/long-gap-weights
if [ ! -f "$next/policy_net.safetensors" ]; then
  "$bin/coi" train policy-net -- --init models/weights/policy_net.safetensors --freeze-goal-encoder \
    --distill-guidance 1.0 --lava-loss 3.0 --dagger-labels --dagger-share 0.25 \
    --dagger "$root/k10-committed" --steps 1500 --lr 2e-4 \
    --out "$cache/train/long-gap" --export "$next"
fi
cp -n models/weights/instruction_embeddings.* "$next/"

for w in committed long-gap; do
  dir=$next; [ "$w" = committed ] && dir=$(pwd)/models/weights
  [ -f "$root/$w-curve/goal_reaching.json" ] || (cd training && "../$python" -m coi_training.goal_reaching \
    --weights "$dir" --split validation --starts 100 --deltas 2,4,6,8,10 --scales 1 --seed 0 \
    --breakdown --out "$root/$w-curve")
done
