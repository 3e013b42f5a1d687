#!/usr/bin/env bash
# The main job: set-up, build, then charge the paper's cell from SOC 0.3 to 0.8 with the
# model-based governor and with CC-CV, writing trajectories and plots to runs/main/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release -p battery-sim
out=runs/main
mkdir -p "$out"
sim=target/release/battery-sim
for protocol in governor cccv; do
  echo "== $protocol"
  "$sim" simulate --protocol "$protocol" --c-rate 1.8 --dt 1 \
    --out "$out/$protocol.csv" --plot "$out/$protocol.png"
done
echo "trajectories and plots in $out/"
