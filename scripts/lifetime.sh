#!/usr/bin/env bash
# The lifetime benchmark (issue 28): CC-CV at 5 rates, the governor at 4 plating margins and
# DDPG at 3 prices on lithium lost x 3 seeds (trained and cycled under the plant's BMS current
# limit), each over 500 cycles of 8 spread cells, at 25 °C and 10 °C, two trainings at a time
# against one plant server on loopback. Runs go to
# runs/lifetime/ (or $1); the table, figure, report and timing are copied to
# docs/study/lifetime/. Extra arguments after the directory go to `ddpg-agent lifetime`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release -p battery-sim -p ddpg-agent
export OPENBLAS_NUM_THREADS=1   # one BLAS thread per learner: more only contend
out=${1:-runs/lifetime}
shift || true
source scripts/serve-loopback.sh "$out"
target/release/ddpg-agent lifetime --endpoint "$endpoint" --jobs "${JOBS:-2}" --bms-current-limit \
    --out "$out" "$@"
mkdir -p docs/study/lifetime
cp "$out"/lifetime.csv "$out"/lifetime.md "$out"/pareto.png "$out"/timing.json "$out"/config.toml docs/study/lifetime/
echo "report: docs/study/lifetime/lifetime.md"
