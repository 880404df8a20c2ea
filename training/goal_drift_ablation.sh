#!/usr/bin/env bash
# The paper's Table 3 Goal Drift ablation: the `coi` Imaginator trained on each variant of the
# triplets (goal_drift, backward_only, forward_only, backward_once_fixed) with one equal budget,
# its decoding chosen on validation, then scored on the test split's imaginations and on
# `coi eval`'s five tasks (evaluation seeds) with the committed PolicyNet. Resumable: a variant's
# training checkpoints under $COI_CACHE/train/goal-drift-ablation/<variant>, and a finished stage
# is kept. The `coi eval` runs come after every training, on a machine left otherwise idle.
#   training/goal_drift_ablation.sh [steps] [seeds]
# Needs target/release/coi (cargo build --release), the play data (`coi collect`, `coi drift`)
# and its token caches (rebuilt here with the committed codebook when missing). Writes
# docs/results/goal_drift_ablation.{md,json}.
set -euo pipefail
cd "$(dirname "$0")/.."
steps=${1:-1000}
seeds=${2:-20}
py=.venv/bin/python
cache=${COI_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/coi}
source training/token_caches.sh
root=$cache/train/goal-drift-ablation
variants=(goal_drift backward_only forward_only backward_once_fixed)
for v in "${variants[@]}"; do
  dir=$root/$v
  # The committed weights with this variant's imaginator in place of the committed one.
  if ! grep -q '"decoding"' "$dir/weights/imaginator.json" 2>/dev/null; then
    mkdir -p "$dir/weights"
    cp models/weights/* "$dir/weights/"
    rm "$dir/weights/imaginator.json"
    $py -m coi_training.train_imaginator --steps "$steps" --validate-every 250 --checkpoint-every 250 \
      --batch 128 --lr 0.0006 --dim 128 --motion-layers 3 --painter-layers 3 --seed 0 \
      --variant "$v" --out "$dir/run" --export "$dir/weights"
    $py -m coi_training.imagination_report select --weights "$dir/weights"
  fi
done
# The closed-loop runs after every training: their goals' ages depend on the machine's load.
for v in "${variants[@]}"; do
  target/release/coi eval --methods coi --seeds "$seeds" --weights-dir "$root/$v/weights" --out "$root/$v/eval"
done
$py -m coi_training.goal_drift_ablation --root "$root" --variants "${variants[@]}"
