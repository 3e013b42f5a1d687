#!/usr/bin/env bash
# The paper's study at full scale (issue 9): reduced and full state, 5 seeds each, 3000
# episodes on the fresh cell and 1500 on the aged one from each fresh checkpoint, two
# trials at a time against one plant server on loopback; then the limits scenarios
# (plating, ambient) with SCENARIO_SEEDS seeds (default 3), after the lifetime benchmark
# (scripts/lifetime.sh; LIFETIME=0 leaves it out). Runs go to runs/study/; the
# report, its figures and the timing are copied to docs/study/. STUDY_CONFIG names a TOML
# file of TrainConfig fields for every run.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release -p battery-sim -p ddpg-agent
export OPENBLAS_NUM_THREADS=1   # one BLAS thread per learner: more only contend
out=${1:-runs/study}
# The lifetime benchmark first (LIFETIME=0 skips it): the study's report gains its section.
if [ "${LIFETIME:-1}" != 0 ]; then
  bash scripts/lifetime.sh "$out/lifetime"
fi
source scripts/serve-loopback.sh "$out"
target/release/ddpg-agent experiment --endpoint "$endpoint" ${STUDY_CONFIG:+--config "$STUDY_CONFIG"} --seeds "${SEEDS:-5}" --jobs "${JOBS:-2}" \
  --scenarios plating,ambient --scenario-seeds "${SCENARIO_SEEDS:-3}" --out "$out"
mkdir -p docs/study
cp "$out"/report.md "$out"/*.png "$out"/timing.json "$out"/config.toml docs/study/
echo "report: docs/study/report.md"
