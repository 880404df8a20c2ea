#!/usr/bin/env bash
# The whole test suite: installs what is missing, checks formatting and lints, runs every
# test of the workspace (unit tests and the integration tests that start real processes).
set -euo pipefail
cd "$(dirname "$0")"
./setup.sh --no-run
cargo fmt --all -- --check
cargo clippy --all-targets --quiet -- -D warnings
cargo test --workspace --release
