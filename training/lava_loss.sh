#!/usr/bin/env bash
# The lava loss on the PolicyNet of DAgger round 2 at k = 2 (committed until the lava loss
# replaced it; commit c75d842), on training seeds and the validation split only (resumable: a
# finished step is skipped; outputs under $COI_CACHE/dagger):
#   1. rollouts of that network with oracle goals at k = 2 on fresh training seeds:
#      the five tasks (offset 70) and, with lava guarded (a move onto lava replaced by the
#      expert's label, so the episode goes on in the caves), stone (offset 100);
#   2. that network fine-tuned on the play data plus those states with itself as the
#      teacher (KL to its own logits, φ frozen) and WEIGHT × −log(1 − p(a move onto lava)) on
#      every state beside lava: the same policy, less the one mistake no label teaches;
#   3. the candidate and that network side by side on the 10 common training seeds
#      (offset 40, oracle at k = 2, 500 steps), and the candidate's validation curve.
#
#   training/lava_loss.sh [WEIGHT]      (default 1; run from the repository root)
set -euo pipefail
weight=${1:-1}
cache=${COI_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/coi}
root=$cache/dagger
bin=${COI_BIN:-target/release}
python=.venv/bin/python
mkdir -p "$root"
committed=$root/k2-round-2-committed
if [ ! -f "$committed/policy_net.safetensors" ]; then
  mkdir -p "$committed"
  for f in policy_net.safetensors policy_net.json instruction_embeddings.safetensors instruction_embeddings.json; do
    git show "c75d842:models/weights/$f" > "$committed/$f"
  done
fi

"$bin/coi" dagger --out "$root/lava-round" --weights-dir "$committed" --methods oracle \
  --seeds 10 --offset 70 --steps 500 --every 2
"$bin/coi" dagger --out "$root/lava-guarded" --weights-dir "$committed" --methods oracle \
  --tasks stone --seeds 30 --offset 100 --steps 500 --every 2 --guard-lava

next=$root/lava-weights-$weight
if [ ! -f "$next/policy_net.safetensors" ]; then
  "$bin/coi" train policy-net -- --init "$committed/policy_net.safetensors" --freeze-goal-encoder \
    --distill-guidance 1.0 --lava-loss "$weight" --dagger-share 0.25 --dagger-lava-weight 4 \
    --dagger "$root/lava-round" "$root/lava-guarded" --steps 1500 --lr 2e-4 \
    --out "$cache/train/lava-$weight" --export "$next"
fi
cp -n "$committed"/instruction_embeddings.* "$next/"

[ -f "$root/lava-curve-$weight/goal_reaching.json" ] || (cd training && "../$python" -m coi_training.goal_reaching \
  --weights "$next" --split validation --starts 100 --deltas 2,4,6,8,10 --scales 1 --seed 0 \
  --out "$root/lava-curve-$weight")
for w in committed "lava-weights-$weight"; do
  dir=$next; [ "$w" = committed ] && dir=$committed
  "$bin/coi" dagger --out "$root/lava-select-$w" --weights-dir "$dir" --methods oracle \
    --seeds 10 --offset 40 --steps 500 --every 2
done
# On the states beside lava that the old network visited on the common seeds: how much
# probability each network gives to a move onto lava.
(cd training && "../$python" -m coi_training.lava_report --weights "$committed" "$next" \
  --rollouts "$root/lava-select-committed")
