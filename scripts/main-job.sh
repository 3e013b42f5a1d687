#!/usr/bin/env bash
# The main job: set-up, build, start the plant server on loopback, train the DDPG agent
# (reduced state, 3000 episodes) against it, and write plots to runs/main/:
#   learning_curves.png  the paper's Fig. 2 panels a-e
#   validation.png       the learned charge beside the governor and CC-CV
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release -p battery-sim -p ddpg-agent
export OPENBLAS_NUM_THREADS=1   # one BLAS thread: more only contend with the server
out=${1:-runs/main}
mkdir -p "$out"
target/release/battery-sim serve --addr 127.0.0.1:0 > "$out/server.addr" 2> "$out/server.log" &
server=$!
trap 'kill $server 2>/dev/null || true' EXIT
for _ in $(seq 100); do grep -q "listening on" "$out/server.addr" 2>/dev/null && break; sleep 0.1; done
endpoint="http://$(sed -n 's/^listening on //p' "$out/server.addr")"
target/release/ddpg-agent train --endpoint "$endpoint" --obs reduced --episodes 3000 --out "$out"
echo "run directory: $out (summary.json, metrics.csv, learning_curves.png, validation.png)"
