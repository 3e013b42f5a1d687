#!/usr/bin/env bash
# Set-up plus the whole test suite: unit, physics and end-to-end tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo test --release --workspace
