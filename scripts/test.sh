#!/usr/bin/env bash
# Set-up plus the whole test suite: unit, physics and end-to-end tests (Rust, then Python).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export OPENBLAS_NUM_THREADS=1  # see README: one BLAS thread for the agent
# The end-to-end tests start the real binaries: build them first (cargo test alone builds
# only the binaries of packages that have integration tests).
cargo build --release --workspace --bins
cargo test --release --workspace
# The Python client against the release server built above, in fresh virtual environments
# with the newest releases and with the lowest versions client-py/pyproject.toml allows.
bash scripts/python-versions.sh newest
bash scripts/python-versions.sh lowest
# battery-sim's pybamm-spme form against PyBaMM's SPMe and DFN on BPX cells (docs/fidelity.md).
bash scripts/pybamm-check.sh
