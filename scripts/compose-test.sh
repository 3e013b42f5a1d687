#!/usr/bin/env bash
# The compose test: docker-compose.yml and docker/Dockerfile run for real, on podman, as root
# on a Debian 12 machine. It
#   1. installs what it needs (apt: podman, runc, netavark, iptables, debootstrap; podman-compose
#      from PyPI into a virtualenv of its own);
#   2. runs podman with a private configuration, storage and network directory under a temporary
#      directory (CONTAINERS_CONF, CONTAINERS_STORAGE_CONF, CONTAINERS_REGISTRIES_CONF): runc,
#      cgroupfs, no default ulimits; /etc/containers and ~/.config are only read, never written;
#   3. makes the base images that no reachable registry serves: debian:bookworm by debootstrap
#      from Debian's mirror (cached as a tarball), and a stand-in for rust:1-bookworm from it
#      plus the host's Rust toolchain (docker/toolchain.Dockerfile);
#   4. builds the project's image with podman-compose from the compose file (docker/Dockerfile,
#      cargo's registry and target directory in cache mounts kept between runs);
#   5. starts the server, runs the compose file's health check until it passes (podman 4.3 has
#      no health-check timer without systemd, and podman-compose ignores service_healthy
#      before podman 4.6, so this script runs the checks and starts the agent only then);
#   6. trains the agent for a short run (AGENT_EPISODES=30) into ./runs/compose-test and checks
#      its summary.json and metrics.csv from the host;
#   7. on exit, whatever happened, takes everything down: no container, pod, network, volume or
#      image is left, the private storage is deleted, and netavark's host state (iptables
#      chains, ip_forward, /run/containers) is put back as it was found.
# Caches (base tarball, cargo caches, the virtualenv) are in $COMPOSE_TEST_CACHE
# (~/.cache/battery-sim-compose-test); delete it for a cold run.
#
# Settings: COMPOSE_TEST_EPISODES (30), COMPOSE_TEST_CACHE, COMPOSE_TEST_MIRROR (Debian's
# mirror, http://deb.debian.org/debian), COMPOSE_TEST_BASE_MAX_AGE_DAYS (14: the base is made
# again when older), COMPOSE_TEST_HEALTH_TIMEOUT_S (180), COMPOSE_TEST_AGENT_TIMEOUT_S (1200),
# COMPOSE_TEST_RUST_SYSROOT (the toolchain to copy in; default: `rustc --print sysroot`).
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$PWD

episodes=${COMPOSE_TEST_EPISODES:-30}
cache=${COMPOSE_TEST_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/battery-sim-compose-test}
mirror=${COMPOSE_TEST_MIRROR:-http://deb.debian.org/debian}
base_max_age_days=${COMPOSE_TEST_BASE_MAX_AGE_DAYS:-14}
health_timeout_s=${COMPOSE_TEST_HEALTH_TIMEOUT_S:-180}
agent_timeout_s=${COMPOSE_TEST_AGENT_TIMEOUT_S:-1200}
podman_compose_version=1.6.0
run_name=compose-test

t_start=$(date +%s)
phase_start=$t_start
timings=()
log() { printf '[compose-test %s] %s\n' "$(date +%H:%M:%S)" "$*" >&2; }
phase_done() { # name: records the time since the previous phase ended
  local now
  now=$(date +%s)
  timings+=("$(printf '%-22s %4d s' "$1" $((now - phase_start)))")
  phase_start=$now
}
die() { log "FAIL: $*"; exit 1; }
# Long commands run in the background so that a signal reaches the trap at once (bash holds
# a trap until a foreground command ends); the clean-up ends what is still running.
child=
bg_run() { "$@" & child=$!; wait "$child"; local rc=$?; child=; return "$rc"; }
kill_tree() { # pid: the process and its descendants, by pid
  local p
  for p in $(ps -o pid= --ppid "$1" 2>/dev/null); do kill_tree "$p"; done
  kill -TERM "$1" 2>/dev/null
}

[ "$(id -u)" -eq 0 ] || die "run as root (podman here runs rootful; debootstrap needs root)"

# --- 1. packages --------------------------------------------------------------------------
need_apt=()
for pkg in podman runc conmon netavark aardvark-dns iptables catatonit debootstrap; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
if [ ${#need_apt[@]} -gt 0 ]; then
  log "apt-get install ${need_apt[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${need_apt[@]}" >/dev/null
fi
mkdir -p "$cache"
# One run at a time on a machine: the caches, the host's firewall chains and /run are shared.
exec 9>"$cache/lock"
flock -w 3600 9 || die "another compose test still holds $cache/lock after an hour"
venv=$cache/venv
if ! "$venv/bin/podman-compose" --version 2>/dev/null | grep -q "$podman_compose_version"; then
  log "podman-compose $podman_compose_version into $venv"
  rm -rf "$venv"
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q "podman-compose==$podman_compose_version"
fi
podman_compose=$venv/bin/podman-compose
phase_done "packages"

# --- 2. a private engine configuration ------------------------------------------------------
work=$(mktemp -d "${TMPDIR:-/var/tmp}/battery-sim-compose-test.XXXXXX")
proj=bsct$$
# netavark (rootful) keeps its state in /run/containers/networks and changes the host's
# firewall and ip_forward; note what was there so that the clean-up can put it back.
# (runc and podman likewise make /run/runc and /run/netns.)
run_dirs_made=()
for d in /run/containers /run/runc /run/netns; do [ -e "$d" ] || run_dirs_made+=("$d"); done
ip_forward_before=$(cat /proc/sys/net/ipv4/ip_forward 2>/dev/null || echo "")
iptables_before=$(iptables-save 2>/dev/null | grep -E '^:NETAVARK' || true)

# Takes down everything in a work directory's private storage and deletes the directory; the
# project's containers first, with podman-compose when its project name is given.
teardown_work() { # dir [project]
  local dir=$1 project=${2:-} left id
  # The runc containers of that run or of a build (bundles under the work directory, or
  # buildah's under $cache/tmp), which a killed podman leaves running.
  for id in $(runc list 2>/dev/null | awk -v a="$dir/" -v b="$cache/tmp/" \
      'NR > 1 && (index($4, a) == 1 || index($4, b) == 1) { print $1 }'); do
    runc kill "$id" KILL 2>/dev/null; sleep 1; runc delete -f "$id" 2>/dev/null
  done
  if [ -f "$dir/conf/storage.conf" ]; then
    (
      # Never the user's storage: that directory's configuration, whatever the environment says.
      export CONTAINERS_CONF=$dir/conf/containers.conf
      export CONTAINERS_STORAGE_CONF=$dir/conf/storage.conf
      export CONTAINERS_REGISTRIES_CONF=$dir/conf/registries.conf
      if [ -n "$project" ]; then
        (cd "$repo" && timeout 120 "$podman_compose" -p "$project" down -v -t 5 \
          >"$dir/down.log" 2>&1) \
          || { log "podman-compose down failed:"; tail -5 "$dir/down.log" >&2; }
      fi
      podman rm -a -f -t 0 >/dev/null 2>&1
      podman pod rm -a -f >/dev/null 2>&1
      podman volume rm -a -f >/dev/null 2>&1
      podman network ls --format '{{.Name}}' 2>/dev/null | grep -vx podman \
        | xargs -r podman network rm -f >/dev/null 2>&1
      podman rmi -a -f >/dev/null 2>&1
      left=$(
        podman ps -a -q; podman pod ps -q; podman volume ls -q; podman images -a -q
        podman network ls --format '{{.Name}}' | grep -vx podman
      )
      [ -z "$left" ] || { log "left behind in the private storage: $(echo $left)"; exit 1; }
    ) || return 1
  fi
  # Anything still mounted under the directory (debootstrap's /proc, overlay layers).
  awk -v w="$dir/" 'index($2, w) == 1 { print $2 }' /proc/mounts | sort -r \
    | xargs -r -n1 umount -l 2>/dev/null
  rm -rf --one-file-system "$dir"
}

# A run killed before its clean-up (SIGKILL, a CI timeout) left its work directory: clear it.
if [ -s "$cache/current-run" ]; then
  stale=$(cat "$cache/current-run")
  case $stale in
    */battery-sim-compose-test.*)
      if [ -d "$stale" ]; then
        log "clearing $stale, left by a killed run"
        teardown_work "$stale" || log "could not clear all of it"
      fi ;;
  esac
fi
# buildah's per-build directories of builds that were killed (this run holds the lock: no
# build of another run is under way).
rm -rf --one-file-system "$cache"/tmp/buildah[0-9]*
echo "$work" >"$cache/current-run"

cleanup() {
  local rc=$?
  set +e
  trap - EXIT INT TERM
  [ -n "${logs_pid:-}" ] && kill "$logs_pid" 2>/dev/null
  [ -n "$child" ] && { kill_tree "$child"; wait "$child" 2>/dev/null; }
  log "taking the project down"
  if teardown_work "$work" "$proj"; then
    rm -f "$cache/current-run"
  elif [ "$rc" -eq 0 ]; then
    rc=1
  fi
  # netavark's host state, if this run made it and no network of anyone else's uses it now:
  # the chains it added (no rule of a network left in them), ip_forward, /run/containers.
  netavark_idle=0
  if [ "$(iptables -S NETAVARK_FORWARD 2>/dev/null | wc -l)" -le 1 ] \
    && [ "$(iptables -t nat -S NETAVARK-HOSTPORT-DNAT 2>/dev/null | wc -l)" -le 1 ] \
    && [ -z "$(ls -A /run/containers/networks/aardvark-dns 2>/dev/null)" ]; then
    netavark_idle=1
  fi
  if [ "$netavark_idle" -eq 1 ] && [ -z "$iptables_before" ]; then
    for table in filter nat; do
      # The jumps from the built-in chains, then the NETAVARK chains themselves.
      iptables -t "$table" -S 2>/dev/null \
        | grep -E '^-A (INPUT|FORWARD|OUTPUT|PREROUTING|POSTROUTING) .*-j NETAVARK' \
        | while IFS= read -r rule; do echo "${rule#-A }" | xargs iptables -t "$table" -D; done
      chains=$(iptables -t "$table" -S 2>/dev/null | awk '$1 == "-N" && $2 ~ /^NETAVARK/ { print $2 }')
      for c in $chains; do iptables -t "$table" -F "$c"; done
      for c in $chains; do iptables -t "$table" -X "$c"; done
    done
  fi
  [ "$netavark_idle" -eq 1 ] && [ -n "$ip_forward_before" ] \
    && echo "$ip_forward_before" >/proc/sys/net/ipv4/ip_forward 2>/dev/null
  for d in "${run_dirs_made[@]}"; do
    case $d in
      /run/containers)  # netavark's IPAM database and DNS configuration
        [ "$netavark_idle" -eq 1 ] && rm -rf /run/containers ;;
      /run/netns)  # podman bind-mounts it on itself; only if no namespace is left in it
        if [ -z "$(ls -A /run/netns 2>/dev/null)" ]; then
          umount /run/netns 2>/dev/null; rmdir /run/netns
        fi ;;
      *) rmdir "$d" 2>/dev/null ;;                 # only if empty
    esac
  done
  phase_done "teardown"
  log "wall times:"
  printf '    %s\n' "${timings[@]}" >&2
  if [ "$rc" -eq 0 ]; then verdict=PASSED; else verdict="FAILED (exit $rc)"; fi
  log "total $(( $(date +%s) - t_start )) s; $verdict"
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

mkdir -p "$work/conf" "$work/storage" "$work/run" "$work/networks" "$cache/tmp"
cat >"$work/conf/containers.conf" <<EOF
[containers]
# setrlimit is not permitted in these sandboxes: inherit the limits instead of setting any.
default_ulimits = []
[network]
network_config_dir = "$work/networks"
[engine]
# crun refuses the hybrid cgroup layout here; runc with cgroupfs (no systemd) works.
runtime = "runc"
cgroup_manager = "cgroupfs"
events_logger = "file"
events_logfile_path = "$work/run/events.log"
tmp_dir = "$work/run/libpod"
# Also where buildah keeps RUN --mount=type=cache directories: kept between runs.
image_copy_tmp_dir = "$cache/tmp"
EOF
cat >"$work/conf/storage.conf" <<EOF
[storage]
driver = "overlay"
graphroot = "$work/storage"
runroot = "$work/run/storage"
EOF
# No registry is reachable: never search one for a short name.
cat >"$work/conf/registries.conf" <<EOF
unqualified-search-registries = []
EOF
export CONTAINERS_CONF=$work/conf/containers.conf
export CONTAINERS_STORAGE_CONF=$work/conf/storage.conf
export CONTAINERS_REGISTRIES_CONF=$work/conf/registries.conf
export TMPDIR=$cache/tmp  # buildah takes TMPDIR over image_copy_tmp_dir
podman info --format '{{.Host.OCIRuntime.Name}} {{.Store.GraphRoot}}' >/dev/null \
  || die "podman does not start with the private configuration"
log "podman $(podman version --format '{{.Client.Version}}'), storage in $work"

# --- 3. base images ---------------------------------------------------------------------
base_tar=$cache/debian-bookworm-minbase.tar
if [ -s "$base_tar" ] && [ -z "$(find "$base_tar" -mtime +"$base_max_age_days")" ]; then
  log "Debian base from the cache ($base_tar)"
else
  log "Debian base by debootstrap from $mirror"
  rootfs=$work/rootfs
  bg_run debootstrap --variant=minbase bookworm "$rootfs" "$mirror" >"$work/debootstrap.log" 2>&1 \
    || { tail -20 "$work/debootstrap.log" >&2; die "debootstrap failed"; }
  # What the official image has beside the packages: the updates and security suites, and
  # debuerreotype's apt/dpkg settings (no unpacking fsync, no .debs or translations kept).
  rm -f "$rootfs/etc/apt/sources.list"
  cat >"$rootfs/etc/apt/sources.list.d/debian.sources" <<EOF
Types: deb
URIs: $mirror
Suites: bookworm bookworm-updates
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg

Types: deb
URIs: ${mirror%/debian}/debian-security
Suites: bookworm-security
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
EOF
  echo 'force-unsafe-io' >"$rootfs/etc/dpkg/dpkg.cfg.d/docker-apt-speedup"
  cat >"$rootfs/etc/apt/apt.conf.d/docker-clean" <<'EOF'
DPkg::Post-Invoke { "rm -f /var/cache/apt/archives/*.deb /var/cache/apt/archives/partial/*.deb /var/cache/apt/*.bin || true"; };
APT::Update::Post-Invoke { "rm -f /var/cache/apt/archives/*.deb /var/cache/apt/archives/partial/*.deb /var/cache/apt/*.bin || true"; };
Dir::Cache::pkgcache "";
Dir::Cache::srcpkgcache "";
EOF
  echo 'Acquire::Languages "none";' >"$rootfs/etc/apt/apt.conf.d/docker-no-languages"
  rm -rf "$rootfs"/var/lib/apt/lists/* "$rootfs"/var/cache/apt/*.bin \
    "$rootfs"/var/cache/apt/archives/*.deb
  awk -v w="$rootfs/" 'index($2, w) == 1 { print $2 }' /proc/mounts | sort -r \
    | xargs -r -n1 umount -l
  tar --numeric-owner -C "$rootfs" -cf "$base_tar.tmp" .
  mv "$base_tar.tmp" "$base_tar"
  rm -rf --one-file-system "$rootfs"
fi
debian_image=localhost/battery-sim-test/debian:bookworm
podman import --quiet --change 'CMD ["bash"]' "$base_tar" "$debian_image" >/dev/null
phase_done "debian base"

# The rust:1-bookworm stand-in: the host's toolchain, hard-linked into a build context where
# possible (copied otherwise), plus the CA certificates the host trusts beyond Debian's set
# (a TLS-intercepting proxy here: cargo inside the build must trust it as the host does).
sysroot=${COMPOSE_TEST_RUST_SYSROOT:-$(rustc --print sysroot)}
[ -x "$sysroot/bin/cargo" ] && [ -x "$sysroot/bin/rustc" ] || die "no cargo and rustc in $sysroot"
ctx=$work/toolchain-context
mkdir -p "$ctx/toolchain" "$ctx/ca-certificates"
cp -al "$sysroot/bin" "$sysroot/lib" "$ctx/toolchain/" 2>/dev/null \
  || cp -a "$sysroot/bin" "$sysroot/lib" "$ctx/toolchain/"
[ -d "$sysroot/libexec" ] && { cp -al "$sysroot/libexec" "$ctx/toolchain/" 2>/dev/null \
  || cp -a "$sysroot/libexec" "$ctx/toolchain/"; }
# The certificates in the host's bundle that no file of Debian's ca-certificates holds.
python3 - /etc/ssl/certs/ca-certificates.crt /usr/share/ca-certificates "$ctx/ca-certificates" \
  <<'EOF' \
  || die "could not read the host's CA certificates"
import hashlib, os, re, ssl, sys
bundle, debian_dir, out = sys.argv[1:]
pem = re.compile(r"-----BEGIN CERTIFICATE-----.+?-----END CERTIFICATE-----", re.S)
def certs(path):
    try:
        return pem.findall(open(path, errors="replace").read())
    except OSError:
        return []
def fingerprint(cert):
    return hashlib.sha256(ssl.PEM_cert_to_DER_cert(cert)).hexdigest()
known = {fingerprint(c) for root, _, files in os.walk(debian_dir) for f in files
         if f.endswith(".crt") for c in certs(os.path.join(root, f))}
extra = [c for c in certs(bundle) if fingerprint(c) not in known]
for i, c in enumerate(extra):
    with open(os.path.join(out, f"host-extra-{i}.crt"), "w") as f:
        f.write(c + "\n")
EOF
n_extra=$(find "$ctx/ca-certificates" -name '*.crt' | wc -l)
[ "$n_extra" -eq 0 ] \
  || log "the build trusts $n_extra CA certificate(s) that the host trusts beyond Debian's"
rust_image=localhost/battery-sim-test/rust:bookworm
bg_run podman build --quiet --network host -f "$repo/docker/toolchain.Dockerfile" \
  --build-arg DEBIAN_IMAGE="$debian_image" \
  -t "$rust_image" "$ctx" >/dev/null || die "the toolchain image did not build"
rm -rf "$ctx"
log "toolchain image: $(podman run --rm "$rust_image" rustc --version)"
phase_done "toolchain image"

# --- 4. the project's image, from the compose file -------------------------------------------
export RUST_IMAGE=$rust_image DEBIAN_IMAGE=$debian_image
export BATTERY_SIM_IMAGE=localhost/battery-sim-test/battery-sim:latest
export AGENT_EPISODES=$episodes AGENT_RUN=$run_name
BATTERY_SIM_PORT=$(python3 -c \
  'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
export BATTERY_SIM_PORT
pc() { "$podman_compose" -p "$proj" "$@"; }
log "building the image (podman-compose build; log in $work/build.log while it runs)"
# One service at a time: the second finds every layer in the cache (podman-compose would
# otherwise build both at once).
stamp() { while IFS= read -r line; do printf '%(%H:%M:%S)T %s\n' -1 "$line"; done; }
# Builds on the host's network: a RUN step then needs no netavark network, whose firewall rules
# a killed build would leave behind (the containers' network is the compose project's own).
build_service() {
  pc --podman-build-args='--network host' build "$1" 2>&1 | stamp >"$work/build.log"
}
for svc in battery-sim ddpg-agent; do
  bg_run build_service "$svc" \
    || { tail -40 "$work/build.log" >&2; die "build of $svc failed"; }
  grep -E '^[0-9:]+ (\[[0-9]/[0-9]\] )?STEP' "$work/build.log" | cut -c1-90 \
    | sed "s/^/    $svc| /" >&2
done
log "image $(podman images --format '{{.Repository}}:{{.Tag}} {{.Size}}' "$BATTERY_SIM_IMAGE")"
phase_done "image build"

# --- 5. the server and its health check ----------------------------------------------------
mkdir -p runs
rm -rf "runs/$run_name"
pc up -d battery-sim >"$work/up.log" 2>&1 \
  || { cat "$work/up.log" >&2; die "podman-compose up battery-sim failed"; }
server=$(podman ps -a -q --filter "label=io.podman.compose.project=$proj" \
  --filter label=com.docker.compose.service=battery-sim)
[ -n "$server" ] || die "no battery-sim container"
podman inspect "$server" --format '{{.Config.Healthcheck.Test}}' | grep -q bench \
  || die "the battery-sim container has no bench health check"
log "server up; running its health check (the compose file's bench command) until it passes"
deadline=$(( $(date +%s) + health_timeout_s ))
health_log() { # the server's log and the last health check's output
  podman logs "$server" 2>&1 | tail -20 | sed 's/^/    server| /' >&2
  podman inspect "$server" --format '{{range .State.Health.Log}}{{.Output}}{{"\n"}}{{end}}' \
    2>/dev/null \
    | grep . | tail -3 | sed 's/^/    health check| /' >&2
}
while :; do
  if podman healthcheck run "$server" >/dev/null 2>&1; then break; fi
  state=$(podman inspect "$server" --format '{{.State.Status}} {{.State.Health.Status}}')
  case $state in
    running\ unhealthy | exited* | stopped* | dead*)
      health_log; die "the server is not healthy ($state)" ;;
  esac
  [ "$(date +%s)" -lt "$deadline" ] || { health_log
    die "no passing health check within ${health_timeout_s} s ($state)"; }
  sleep 2
done
[ "$(podman inspect "$server" --format '{{.State.Health.Status}}')" = healthy ] \
  || die "health check passed but the container is not marked healthy"
# The published port answers on the host's loopback too.
timeout 5 bash -c "exec 3<>/dev/tcp/127.0.0.1/$BATTERY_SIM_PORT" \
  || die "nothing listens on the published port 127.0.0.1:$BATTERY_SIM_PORT"
log "server healthy (port 127.0.0.1:$BATTERY_SIM_PORT on the host)"
phase_done "server healthy"

# --- 6. a short training run --------------------------------------------------------------
pc up -d ddpg-agent >"$work/up.log" 2>&1 \
  || { cat "$work/up.log" >&2; die "podman-compose up ddpg-agent failed"; }
agent=$(podman ps -a -q --filter "label=io.podman.compose.project=$proj" \
  --filter label=com.docker.compose.service=ddpg-agent)
[ -n "$agent" ] || die "no ddpg-agent container"
log "agent training: $episodes episodes into runs/$run_name"
podman logs -f "$agent" 2>&1 | sed 's/^/    agent| /' >&2 &
logs_pid=$!
bg_run timeout "$agent_timeout_s" podman wait "$agent" >"$work/agent.rc" \
  || die "the agent did not finish in ${agent_timeout_s} s"
agent_rc=$(cat "$work/agent.rc")
wait "$logs_pid" 2>/dev/null; logs_pid=
[ "$agent_rc" -eq 0 ] || die "the agent exited with $agent_rc"
[ "$(podman inspect "$server" --format '{{.State.Status}}')" = running ] \
  || die "the server is no longer running"
phase_done "agent run"

# --- checks from the host -------------------------------------------------------------------
python3 - "runs/$run_name" "$episodes" <<'EOF' || die "the run's output is not what it should be"
import csv, json, math, os, sys
out, episodes = sys.argv[1], int(sys.argv[2])
summary = json.load(open(os.path.join(out, "summary.json")))
print(f"    summary.json: {json.dumps(summary)}", file=sys.stderr)
rows = list(csv.DictReader(open(os.path.join(out, "metrics.csv"))))
problems = []
if summary.get("episodes") != episodes:
    problems.append(f"episodes {summary.get('episodes')} != {episodes}")
if len(rows) != episodes:
    problems.append(f"metrics.csv has {len(rows)} rows, not {episodes}")
if not summary.get("updates", 0) > 0:
    problems.append("no gradient updates")
for key in ("wall_s", "update_ms", "env_step_ms"):
    v = summary.get(key)
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        problems.append(f"{key} = {v!r}")
if not os.path.exists(os.path.join(out, "policy", "actor.ot")):
    problems.append("no policy/actor.ot")
for p in problems:
    print(f"    {p}", file=sys.stderr)
sys.exit(1 if problems else 0)
EOF
log "runs/$run_name: summary.json and metrics.csv as expected ($episodes episodes)"
phase_done "checks"
