#!/usr/bin/env bash
# The Python client's tests against every version range end client-py/pyproject.toml allows:
#
#     bash scripts/python-versions.sh newest    # the newest releases of every dependency
#     bash scripts/python-versions.sh lowest    # the lowest versions pyproject.toml allows
#
# Each mode builds fresh virtual environments (uv, from PyPI, into a cache that makes the
# next run fast), installs ./client-py in them and runs its tests, printing the versions it
# installed, pytest's counts and the wall time of each part. Two environments per mode,
# because Ray's rllib extra pins gymnasium (ray 2.61: gymnasium==1.2.2), so that the Ray
# extra cannot share one with gymnasium's own newest or lowest release:
#
#   core   ./client-py[dev,examples]   every test but test_ray.py (RLlib's cases skip)
#   ray    ./client-py[dev,ray]        test_ray.py, test_ray_plan.py and the RLlib env's
#                                      cases of test_no_hang.py
#
# `lowest` resolves the dependencies that pyproject.toml names (the package's, and its
# extras') to the lowest versions that it and the other requirements allow (uv's
# --resolution lowest-direct: a requirement of another package, such as Ray's pin of
# gymnasium, can raise one; the script says where), and everything else to the newest.
#
# Environment: BATTERY_SIM_BIN_DIR (the server binaries, as for the tests; default
# target/release), BATTERY_SIM_PY_CACHE (venvs and caches; default
# ~/.cache/battery-sim-python), PYTHON (the interpreter of the venvs; default python3),
# BATTERY_SIM_PY_GROUPS (default "core ray"). Arguments after the mode go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$PWD

MODE=${1:-}
case "$MODE" in
  newest) RESOLUTION=highest ;;
  lowest) RESOLUTION=lowest-direct ;;
  *) echo "usage: $0 newest|lowest [pytest arguments]" >&2; exit 2 ;;
esac
shift
CACHE=${BATTERY_SIM_PY_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/battery-sim-python}
PYTHON=${PYTHON:-python3}
export BATTERY_SIM_BIN_DIR=${BATTERY_SIM_BIN_DIR:-$REPO/target/release}
export UV_CACHE_DIR=${UV_CACHE_DIR:-$CACHE/uv}
export OPENBLAS_NUM_THREADS=1
mkdir -p "$CACHE"

now() { echo "${EPOCHREALTIME/,/.}"; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.0f", b - a }'; }

# uv itself, once, in a venv of its own.
UV=$CACHE/uv-tool/bin/uv
if [ ! -x "$UV" ]; then
  rm -rf "$CACHE/uv-tool"
  "$PYTHON" -m venv "$CACHE/uv-tool"
  "$CACHE/uv-tool/bin/python" -m pip install -q "uv>=0.9"
fi

# The requirements pyproject.toml states for the package and the extras a group installs,
# as uv takes them (lowest-direct lowers exactly these). In `lowest` mode without the dev
# extra's grpcio-tools: its pin of protobuf's floor is not one a user of the package has
# (test_stubs.py, which needs it, then skips; it runs in `newest`).
requirements() {
  "$PYTHON" - "$MODE" "$@" <<'EOF'
import sys, tomllib
project = tomllib.load(open("client-py/pyproject.toml", "rb"))["project"]
mode, extras = sys.argv[1], sys.argv[2:]
for req in project["dependencies"] + [r for extra in extras for r in project["optional-dependencies"][extra]]:
    if not (mode == "lowest" and req.startswith("grpcio-tools")):
        print(req)
EOF
}

# The packages whose versions the report names.
WATCHED="gymnasium grpcio protobuf numpy stable-baselines3 torch ray matplotlib pytest cryptography grpcio-tools"

status=0
summary=()
total_start=$(now)
for group in ${BATTERY_SIM_PY_GROUPS:-core ray}; do
  case "$group" in
    core)
      extras=(dev examples)
      tests=(client-py/tests --ignore=client-py/tests/test_ray.py)
      ;;
    ray)
      extras=(dev ray)
      tests=(client-py/tests/test_ray.py client-py/tests/test_ray_plan.py client-py/tests/test_no_hang.py
             -k "test_ray or rllib")
      ;;
    *) echo "unknown group $group (core, ray)" >&2; exit 2 ;;
  esac
  venv=$CACHE/venv-$MODE-$group
  echo "== $MODE/$group: a fresh venv at $venv, ./client-py[$(IFS=,; echo "${extras[*]}")], resolution $RESOLUTION"
  start=$(now)
  rm -rf "$venv"
  "$UV" venv -q -p "$PYTHON" "$venv"
  reqs=$CACHE/requirements-$group.txt
  requirements "${extras[@]}" > "$reqs"
  # The dev extra comes in through $reqs (less grpcio-tools in `lowest`).
  "$UV" pip install -q -p "$venv/bin/python" --resolution "$RESOLUTION" -r "$reqs" "./client-py[${extras[1]}]"
  install_s=$(since "$start")
  # What was installed, against what pyproject.toml asks for.
  "$venv/bin/python" - "$MODE" "$reqs" $WATCHED <<'EOF'
import re, sys
from importlib import metadata
mode, reqs, watched = sys.argv[1], sys.argv[2], sys.argv[3:]
asked = {}
for line in open(reqs):
    m = re.match(r"([A-Za-z0-9_.-]+)(\[[^\]]*\])?\s*(.*)", line.strip())
    asked[m.group(1).lower()] = m.group(3)
norm = lambda v: re.sub(r"(\.0)+$", "", v)
for name in watched:
    try:
        version = metadata.version(name)
    except metadata.PackageNotFoundError:
        continue
    spec = asked.get(name, "")
    line = f"   {name}=={version}" + (f"   [pyproject: {spec}]" if spec else "")
    bound = re.search(r">=\s*([^,\s]+)", spec)
    if mode == "lowest" and bound and norm(version) != norm(bound.group(1)):
        line += "   above the bound: another requirement raises it"
    print(line)
EOF
  start=$(now)
  set +e
  log=$CACHE/pytest-$MODE-$group.log
  "$venv/bin/python" -m pytest -q -p no:cacheprovider "${tests[@]}" "$@" 2>&1 | tee "$log"
  rc=${PIPESTATUS[0]}
  set -e
  test_s=$(since "$start")
  counts=$(grep -E "(passed|failed|skipped|errors?|deselected).* in [0-9.]+s" "$log" | tail -1 || true)
  summary+=("$MODE/$group: ${counts:-no pytest summary} (exit $rc); install ${install_s} s, tests ${test_s} s")
  [ "$rc" -eq 0 ] || status=1
done
echo "== python-versions $MODE, $(since "$total_start") s in all"
printf '   %s\n' "${summary[@]}"
exit $status
