#!/usr/bin/env bash
# The main job: set-up, build, start the plant server on loopback, train the DDPG agent
# (reduced state, 3000 episodes) against it, and write plots to runs/main/:
#   learning_curves.png  the paper's Fig. 2 panels a-e
#   validation.png       the learned charge beside the governor and CC-CV
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# The same build as scripts/test.sh's (every binary of the workspace, the same features), so
# that the test suite after the main job compiles nothing again.
cargo build --release --workspace --bins
export OPENBLAS_NUM_THREADS=1   # one BLAS thread: more only contend with the server
out=${1:-runs/main}
source scripts/serve-loopback.sh "$out"
target/release/ddpg-agent train --endpoint "$endpoint" --obs reduced --episodes 3000 --out "$out"
echo "run directory: $out (summary.json, metrics.csv, learning_curves.png, validation.png)"
