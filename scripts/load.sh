#!/usr/bin/env bash
# Load benchmark: how many axes at 10 kHz each `flexid serve` keeps up with in real time,
# observer + EKF + RLS on every sample. The client (examples/load.rs) is a separate
# process on the same machine, talking HTTP over loopback; both are release builds.
#   bash scripts/load.sh [SECONDS] [AXES ...]      (default: 20 s, 50 100 150 200)
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-20}
shift || true
counts=${*:-50 100 150 200}
cargo build --release --quiet --bin flexid --example load
dir=$(mktemp -d)
port=18091
trap 'kill $pid 2>/dev/null || true; rm -rf "$dir"' EXIT
target/release/flexid serve --bind 127.0.0.1:$port --db "$dir/load.db" 2>/dev/null &
pid=$!
for _ in $(seq 50); do curl -sf localhost:$port/healthz >/dev/null && break; sleep 0.1; done
echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
for n in $counts; do
  target/release/examples/load --base http://127.0.0.1:$port --axes "$n" --seconds "$seconds" || true
  echo "  server peak RSS: $(grep VmHWM /proc/$pid/status | awk '{print $2/1024 " MB"}')"
done
