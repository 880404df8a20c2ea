#!/usr/bin/env bash
# The Goal Generator from play data to its report, resumably (imaginations and checkpoints
# under $COI_CACHE/train/goal-generator; each stage picks up where it stopped):
#   training/goal_generator.sh [mse steps] [policy steps]
# Needs target/release/coi (cargo build --release), the play data (`coi collect`, `coi drift`) and its token caches (rebuilt here with the
# committed codebook when missing). Writes models/weights/goal_generator.* and
# docs/results/goal_generator.*.
set -euo pipefail
cd "$(dirname "$0")/.."
mse_steps=${1:-2000}
policy_steps=${2:-1500}
py=.venv/bin/python
cache=${COI_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/coi}
source training/token_caches.sh
$py -m coi_training.train_goal_generator prepare
$py -m coi_training.train_goal_generator train --design mse --steps "$mse_steps"
$py -m coi_training.train_goal_generator train --design policy --steps "$policy_steps"
$py -m coi_training.goal_generator_report select
# Validation's margin is small at 200 starts; the two paths then meet in closed loop on
# training seeds at `coi`'s k, with synchronous goals as `coi eval` runs them (resumable: a
# finished cell is kept), and the larger mean share of the expert becomes the card's `chosen`.
training/goal_interval.sh
$py -m coi_training.goal_generator_report report
