#!/usr/bin/env bash
# The README's test command: set-up, formatting, lints, then every test.
set -euo pipefail
cd "$(dirname "$0")/.."
PQM_PROFILE=dev ./scripts/setup.sh
echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy -D warnings"
cargo clippy --locked --workspace --all-targets -- -D warnings
echo "== cargo test"
cargo test --locked --workspace
