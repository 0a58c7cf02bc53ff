#!/usr/bin/env bash
# End-to-end ingestion throughput of one axis (observer + EKF + RLS on every sample):
# a 20 s simulated traverse (200 000 samples at 10 kHz) posted as CSV and as packed f64,
# each five times to a fresh axis of a release server on loopback.
#   bash scripts/ingest_throughput.sh
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/flexid
dir=$(mktemp -d)
trap 'kill $pid 2>/dev/null || true; rm -rf "$dir"' EXIT
$bin simulate --scenario traverse --out "$dir/s.csv" 2>/dev/null
python3 - "$dir/s.csv" "$dir/s.bin" <<'PY'
import csv, struct, sys
rows = list(csv.DictReader(open(sys.argv[1])))
with open(sys.argv[2], "wb") as f:
    for r in rows:
        f.write(struct.pack("<4d", float(r["t"]), float(r["u"]), float(r["f"]), float(r["ddy"])))
PY
port=18090
$bin serve --bind 127.0.0.1:$port --db "$dir/db.sqlite" 2>/dev/null &
pid=$!
for _ in $(seq 50); do curl -sf localhost:$port/healthz >/dev/null && break; sleep 0.1; done
for fmt in csv bin; do
  ct=$([ $fmt = csv ] && echo text/csv || echo application/octet-stream)
  for i in 1 2 3 4 5; do
    id="$fmt$i"
    curl -sf -XPOST localhost:$port/v1/axes -d "{\"id\":\"$id\",\"sample_period_s\":1e-4}" >/dev/null
    start=$(date +%s.%N)
    curl -sf -XPOST localhost:$port/v1/axes/$id/samples -H "Content-Type: $ct" --data-binary @"$dir/s.$fmt" >/dev/null
    end=$(date +%s.%N)
    python3 -c "s=$end-$start; print(f'$fmt run $i: {s:.3f} s for 200000 samples = {200000/s/1e3:.0f} k samples/s = {20/s:.0f}x real time at 10 kHz')"
  done
done
