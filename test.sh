#!/usr/bin/env bash
# The whole test suite: installs what is missing, checks formatting and lints, runs every
# test of the workspace (unit tests and the integration tests that start real processes).
set -euo pipefail
cd "$(dirname "$0")"
./setup.sh --no-run
# The live view's test looks at its page in a real headless browser (the system's Chromium).
if ! command -v chromium >/dev/null; then
  echo "test.sh: installing chromium (for tests/tests/live_view.rs)"
  sudo_cmd=""
  [ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
  $sudo_cmd apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq chromium >/dev/null
fi
cargo fmt --all -- --check
cargo clippy --all-targets --quiet -- -D warnings
# Every deployment the tests open must be gone afterwards: nothing new in /dev/shm, in
# iceoryx2's root folder or in coi's registry of deployment owners. Both lists go through one
# sort in one collation: comm fails on unsorted input.
shared_files() {
  {
    find /dev/shm /tmp/iceoryx2 -name 'coi_*' 2>/dev/null
    find /tmp/iceoryx2/coi-deployments -type f 2>/dev/null
  } | LC_ALL=C sort
}
before=$(shared_files)
cargo test --workspace --release
left=$(LC_ALL=C comm -13 <(echo "$before") <(shared_files))
if [ -n "$left" ]; then
  echo "test.sh: the test suite left $(echo "$left" | wc -l) shared-memory files behind, e.g.:" >&2
  echo "$left" | head -5 >&2
  exit 1
fi
