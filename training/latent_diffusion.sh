#!/usr/bin/env bash
# The `latent-diffusion` Imaginator from play data to its report, resumably (each stage
# checkpoints under $COI_CACHE/train/latent-diffusion and picks up where it stopped):
#   training/latent_diffusion.sh [vae steps] [unet steps]
# Needs the play data (`coi collect`, `coi drift`) and its token caches (rebuilt here with the
# committed codebook when missing). Writes models/weights/latent_diffusion.* and
# docs/results/latent_diffusion.*.
set -euo pipefail
cd "$(dirname "$0")/.."
vae_steps=${1:-1500}
unet_steps=${2:-4000}
py=.venv/bin/python
cache=${COI_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/coi}
source training/token_caches.sh
$py -m coi_training.train_latent_diffusion vae --steps "$vae_steps"
$py -m coi_training.train_latent_diffusion unet --steps "$unet_steps" --vae-steps "$vae_steps"
$py -m coi_training.latent_report select
$py -m coi_training.latent_report report
