#!/usr/bin/env bash
# The README's test command: set-up, the vendored crates' and the size
# limits' checks, formatting, lints, then every test.
set -euo pipefail
cd "$(dirname "$0")/.."
PQM_PROFILE=dev ./scripts/setup.sh
echo "== vendor/check.sh"
vendor/check.sh
echo "== scripts/check_sizes.sh"
scripts/check_sizes.sh
echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy -D warnings"
cargo clippy --locked --workspace --all-targets -- -D warnings
echo "== cargo test"
log=$(mktemp)
trap 'rm -f "$log"' EXIT
set +e
cargo test --locked --workspace 2>&1 | tee "$log"
status=${PIPESTATUS[0]}
set -e
# One closing line over every test binary (cargo prints one per binary).
passed=$(grep -Eo 'test result: [a-zA-Z]+\. [0-9]+ passed' "$log" | grep -Eo '[0-9]+ passed' | awk '{s += $1} END {print s + 0}')
failed=$(grep -Eo '[0-9]+ failed;' "$log" | awk '{s += $1} END {print s + 0}')
echo "tests: $passed passed, $failed failed"
exit "$status"
