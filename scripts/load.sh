#!/usr/bin/env bash
# Load benchmark: how many axes at 10 kHz each `flexid serve` keeps up with in real time,
# observer + EKF + RLS on every sample. The client (examples/load.rs) is a separate
# process on the same machine, talking HTTP over loopback; both are release builds.
#   bash scripts/load.sh [SECONDS] [AXES ...]      (default: 20 s, 50 100 150 200)
#
# Cluster mode (issue 16): a three-node NATS JetStream cluster on loopback (nats-server on
# PATH), then 1, 2 and 3 workers in turn, each time a fresh cluster; the client
# (examples/load_cluster.rs) publishes AXES axes at 10 kHz into the stream and reads what
# the workers applied from their /metrics. Everything on this one machine.
#   bash scripts/load.sh --cluster [SECONDS] [AXES] [WORKER COUNTS ...]   (default: 10 s, 40, 1 2 3)
set -euo pipefail
cd "$(dirname "$0")/.."
echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
if [ "${1:-}" = "--cluster" ]; then
  shift
  seconds=${1:-10}
  axes=${2:-40}
  shift 2 || shift $# || true
  counts=${*:-1 2 3}
  cargo build --release --quiet --features examples --bin flexid --example load_cluster
  dir=$(mktemp -d)
  wpids=(); npids=()
  # The CPU seconds (user + system) the processes have used.
  cpu() {
    for p in "$@"; do cat "/proc/$p/stat"; done |
      awk -v hz="$(getconf CLK_TCK)" '{ t += $14 + $15 } END { printf "%.1f", t / hz }'
  }
  # The workers first (SIGTERM: they let their leases go), then the NATS servers.
  stop() {
    for p in "${wpids[@]}"; do kill "$p" 2>/dev/null || true; done
    for p in "${wpids[@]}"; do wait "$p" 2>/dev/null || true; done
    for p in "${npids[@]}"; do kill "$p" 2>/dev/null || true; done
    for p in "${npids[@]}"; do wait "$p" 2>/dev/null || true; done
    wpids=(); npids=()
  }
  trap 'stop; rm -rf "$dir"' EXIT
  for w in $counts; do
    rm -rf "${dir:?}"/*
    for i in 0 1 2; do
      mkdir -p "$dir/n$i"
      cat > "$dir/n$i.conf" <<CONF
listen: "127.0.0.1:1842$i"
server_name: n$i
jetstream { store_dir: "$dir/n$i" }
cluster { name: flexid-load, listen: "127.0.0.1:1862$i",
  routes: ["nats://127.0.0.1:18620", "nats://127.0.0.1:18621", "nats://127.0.0.1:18622"] }
CONF
      nats-server -c "$dir/n$i.conf" 2>"$dir/n$i.log" &
      npids+=($!)
    done
    nats=nats://127.0.0.1:18420,nats://127.0.0.1:18421,nats://127.0.0.1:18422
    bases=""
    for k in $(seq "$w"); do
      target/release/flexid serve --bind 127.0.0.1:1809$k --db "$dir/w$k.db" \
        --nats "$nats" --worker "w$k" 2>"$dir/w$k.log" &
      wpids+=($!)
      bases="$bases${bases:+,}http://127.0.0.1:1809$k"
    done
    for k in $(seq "$w"); do
      for _ in $(seq 900); do curl -sf localhost:1809$k/healthz >/dev/null && break; sleep 0.1; done
    done
    TIMEFORMAT="  the client: %U s user + %S s system CPU"
    time target/release/examples/load_cluster --nats "$nats" --workers "$bases" \
      --axes "$axes" --seconds "$seconds" || true
    echo "  CPU since start: NATS servers $(cpu "${npids[@]}") s, workers $(cpu "${wpids[@]}") s"
    echo "  stream on disk: $(du -sh "$dir" | cut -f1) (three replicas)"
    stop
  done
  exit 0
fi
seconds=${1:-20}
shift || true
counts=${*:-50 100 150 200}
cargo build --release --quiet --features examples --bin flexid --example load
dir=$(mktemp -d)
port=18091
trap 'kill $pid 2>/dev/null || true; rm -rf "$dir"' EXIT
target/release/flexid serve --bind 127.0.0.1:$port --db "$dir/load.db" 2>/dev/null &
pid=$!
for _ in $(seq 50); do curl -sf localhost:$port/healthz >/dev/null && break; sleep 0.1; done
for n in $counts; do
  target/release/examples/load --base http://127.0.0.1:$port --axes "$n" --seconds "$seconds" || true
  echo "  server peak RSS: $(grep VmHWM /proc/$pid/status | awk '{print $2/1024 " MB"}')"
done
