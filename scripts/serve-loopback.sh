# Sourced by the scripts that need a plant server: starts target/release/battery-sim serve
# on an ephemeral loopback port, logs into DIR ($1), stops it on exit, and sets $endpoint.
mkdir -p "$1"
target/release/battery-sim serve --addr 127.0.0.1:0 > "$1/server.addr" 2> "$1/server.log" &
server=$!
trap 'kill $server 2>/dev/null || true' EXIT
for _ in $(seq 100); do grep -q "listening on" "$1/server.addr" 2>/dev/null && break; sleep 0.1; done
endpoint="http://$(sed -n 's/^listening on //p' "$1/server.addr")"
