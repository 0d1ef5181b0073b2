#!/usr/bin/env bash
# The paper's bit-flip study, figures 3 and 4, 3 seeds x 500 epochs, on
# this machine's cores. Extra arguments go to
# `pqm study` (see `target/release/pqm study --help`).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
exec ./target/release/pqm study --out runs/bitflip-study "$@"
