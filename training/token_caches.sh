#!/usr/bin/env bash
# Sourced by the imagination pipelines: builds the play data's tile-token caches with the
# committed codebook when they are missing (so they speak the committed models' codes).
# Needs $py (the venv's python) and $cache (the COI cache folder).
if [ ! -f "$cache/play/cache/test-tiles.npz" ]; then
  scratch=$(mktemp -d)
  $py -m coi_training.tokenize_play --codebook models/weights/tiles.safetensors --out "$scratch/tiles.safetensors"
  rm -rf "$scratch"
fi
