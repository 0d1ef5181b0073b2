#!/usr/bin/env bash
# Idempotent set-up shared by the README's two commands: checks the Rust
# toolchain and builds the workspace. Later issues add MuJoCo, the Fetch
# assets and the Python peers here; each step is skipped when already done.
set -euo pipefail
cd "$(dirname "$0")/.."

need() {
    command -v "$1" >/dev/null 2>&1 || {
        echo "setup: \`$1\` not found: $2" >&2
        exit 1
    }
}
need cargo "install the Rust toolchain (https://rustup.rs), then rerun"
need python3 "install Python 3 (used by the benchmark references)"

profile="${PQM_PROFILE:-release}"
if [ "$profile" = release ]; then
    cargo build --release --locked -p pqm_cli
else
    cargo build --locked -p pqm_cli
fi
