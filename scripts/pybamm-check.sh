#!/usr/bin/env bash
# battery-sim against PyBaMM: tests/pybamm (docs/fidelity.md) in a virtual environment of
# its own, with PyBaMM 26.10 (IDAKLU), bpx 1.1.1 and pytest:
#
#     bash scripts/pybamm-check.sh [pytest arguments]
#
# The venv is built with uv into a cache and kept while the pinned requirements below are
# unchanged, so only the first run downloads anything (about 200 MB). The tests make BPX
# files from PyBaMM's parameter sets, solve PyBaMM's SPMe on them and run battery-sim's
# binary from $BATTERY_SIM_BIN_DIR (default target/release; build it first) on the same
# files; under CI=true a missing PyBaMM or binary fails the run instead of skipping it.
#
# Environment: BATTERY_SIM_BIN_DIR, BATTERY_SIM_PYBAMM_CACHE (the venv and uv's cache;
# default ~/.cache/battery-sim-pybamm), PYTHON (the venv's interpreter; default python3).
# Prints the wall time of the install and of the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$PWD

CACHE=${BATTERY_SIM_PYBAMM_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/battery-sim-pybamm}
PYTHON=${PYTHON:-python3}
export BATTERY_SIM_BIN_DIR=${BATTERY_SIM_BIN_DIR:-$REPO/target/release}
export UV_CACHE_DIR=${UV_CACHE_DIR:-$CACHE/uv}
export PYBAMM_DISABLE_TELEMETRY=true
export OPENBLAS_NUM_THREADS=1
mkdir -p "$CACHE"

# The versions docs/fidelity.md was measured with. bpx is PyBaMM's optional extra for BPX
# files (pybamm[bpx] wants >=1.1.1,<1.2); matplotlib draws the doc's figures
# (tests/pybamm/fidelity.py), the tests need it not.
REQUIREMENTS=("pybamm==26.10" "bpx==1.1.1" "pytest>=8" "matplotlib>=3.8")

now() { echo "${EPOCHREALTIME/,/.}"; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.0f", b - a }'; }
total_start=$(now)

# uv itself, once, in a venv of its own.
UV=$CACHE/uv-tool/bin/uv
if [ ! -x "$UV" ]; then
  rm -rf "$CACHE/uv-tool"
  "$PYTHON" -m venv "$CACHE/uv-tool"
  "$CACHE/uv-tool/bin/python" -m pip install -q "uv>=0.9"
fi

venv=$CACHE/venv
stamp="$("$PYTHON" --version 2>&1) ${REQUIREMENTS[*]}"
start=$(now)
if [ "$(cat "$venv/.requirements" 2>/dev/null)" != "$stamp" ]; then
  echo "== a fresh venv at $venv: ${REQUIREMENTS[*]}"
  rm -rf "$venv"
  "$UV" venv -q -p "$PYTHON" "$venv"
  "$UV" pip install -q -p "$venv/bin/python" "${REQUIREMENTS[@]}"
  echo "$stamp" > "$venv/.requirements"
else
  echo "== the cached venv at $venv: ${REQUIREMENTS[*]}"
fi
"$venv/bin/python" -c 'import pybamm, bpx; print(f"   pybamm {pybamm.__version__}, bpx {bpx.__version__}")'
install_s=$(since "$start")

start=$(now)
set +e
"$venv/bin/python" -m pytest -q -p no:cacheprovider -rA tests/pybamm "$@"
rc=$?
set -e
echo "== pybamm-check: install ${install_s} s, tests $(since "$start") s, $(since "$total_start") s in all (exit $rc)"
exit $rc
