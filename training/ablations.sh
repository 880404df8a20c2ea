#!/usr/bin/env bash
# The paper's Table 3 ablations and its Fig. 7 generalization, on Crafter: the `coi` Imaginator
# trained on each Goal Drift variant of the triplets (goal_drift, backward_only, forward_only,
# backward_once_fixed), with learned goal queries instead of the sentence embedding, and without
# one family of instructions (with the text prior), all with one equal budget, each choosing its
# checkpoint and decoding on validation; then scored on the test split's imaginations and on
# `coi eval` (evaluation seeds) with the committed PolicyNet. Resumable: a variant's
# training checkpoints under <folder>/<row>, and a finished stage
# is kept.
#   training/ablations.sh [steps] [seeds] [folder] [out]
# (defaults: 800 steps, 20 seeds, $COI_CACHE/report/ablations, docs/results; `coi report` runs it
# with its own profile's). Needs the coi binaries ($COI_BIN_DIR, default target/release); installs
# PyTorch (`./setup.sh --training`), records the play data (`coi collect`, `coi drift`) and
# builds its token caches (with the committed codebook) when they are missing. The rows start
# from the weights in $COI_WEIGHTS_DIR (default models/weights). Writes <out>/ablations.{md,json}.
set -euo pipefail
cd "$(dirname "$0")/.."
steps=${1:-800}
seeds=${2:-20}
py=.venv/bin/python
cache=${COI_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/coi}
root=${3:-$cache/report/ablations}
out=${4:-docs/results}
bin=${COI_BIN_DIR:-target/release}
weights=${COI_WEIGHTS_DIR:-models/weights}
$py -c 'import torch' 2>/dev/null || ./setup.sh --training
[ -f "$cache/play/index/triplets.npz" ] || { "$bin/coi" collect && "$bin/coi" drift; }
source training/token_caches.sh
variants=(goal_drift backward_only forward_only backward_once_fixed)
family=collect_sapling

# Trains one row's imaginator (train_imaginator's extra options after the row's name) into
# $root/<row>/weights, the committed weights with it in place of the committed one, and
# chooses its decoding on validation; a row that has its decoding is kept.
imaginator_row() {
  local dir=$root/$1
  shift
  if grep -q '"decoding"' "$dir/weights/imaginator.json" 2>/dev/null; then
    return
  fi
  mkdir -p "$dir/weights"
  cp "$weights"/* "$dir/weights/"
  rm "$dir/weights/imaginator.json"
  $py -m coi_training.train_imaginator --steps "$steps" --validate-every 250 --checkpoint-every 250 \
    --batch 128 --lr 0.0006 --dim 128 --motion-layers 3 --painter-layers 3 --seed 0 \
    --out "$dir/run" --export "$dir/weights" "$@"
  $py -m coi_training.imagination_report select --weights "$dir/weights"
}

# Each stage's closed-loop runs come after its trainings: the goals' ages depend on the
# machine's load. The report is written after each stage.
report() {
  $py -m coi_training.ablations --root "$root" --variants "${variants[@]}" --family "$family" --out "$out"
}

# Stage 1: Table 3's data rows, the Goal Drift variants; and a family held out entirely: the
# imaginator and the text prior trained (and chosen) without any triplet, pair or phrasing of
# collect_sapling, the task where `coi` leads the text prior most.
for v in "${variants[@]}"; do
  imaginator_row "$v" --variant "$v"
done
imaginator_row "without_$family" --hold-out-event "$family"
dir=$root/without_$family
if ! grep -q "\"$family\"" "$dir/weights/text_prior.json"; then
  $py -m coi_training.train_text_prior --weights "$dir/weights" --hold-out-event "$family" --out "$dir/text-prior-run"
fi
for v in "${variants[@]}"; do
  "$bin/coi" eval --methods coi --seeds "$seeds" --weights-dir "$root/$v/weights" --out "$root/$v/eval"
done
task=${family#collect_}
"$bin/coi" eval --methods coi,text-prior --tasks "$task" --seeds "$seeds" --weights-dir "$dir/weights" \
  --out "$dir/eval"
"$bin/coi" eval --methods text-prior --tasks "$task" --seeds "$seeds" --weights-dir "$weights" \
  --out "$root/text_prior_committed/eval"
report

# Stage 2: Table 3's conditioning row. The committed design reads the sentence embedding (the
# InstructPix2Pix row); here learned goal queries read MiniLM's token states instead.
imaginator_row goal_queries --text-conditioning goal_queries
"$bin/coi" eval --methods coi --seeds "$seeds" --weights-dir "$root/goal_queries/weights" \
  --out "$root/goal_queries/eval"
report
