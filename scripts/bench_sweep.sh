#!/usr/bin/env bash
# Orchestration overhead of `xfer run`: the sweep's wall time against the sum
# of its jobs' own times (from the attempts table) divided by the workers.
#   ./scripts/bench_sweep.sh [SPEC]     (default benches/sweep.yaml)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$here/scripts/setup.sh"
cargo build --release --quiet --manifest-path "$here/Cargo.toml" --bins
# XFER_BIN runs another build (e.g. an older commit's) through the same measurement.
xfer="${XFER_BIN:-$here/target/release/xfer}"
spec="${1:-$here/benches/sweep.yaml}"
work="$(mktemp -d)"
cp "$spec" "$work/spec.yaml"
cd "$work"
start=$(date +%s.%N)
"$xfer" run spec.yaml --db bench.sqlite > /dev/null 2>&1
end=$(date +%s.%N)
workers=$(grep -E '^workers:' spec.yaml | awk '{print $2}'); workers=${workers:-$(nproc)}
jobs=$("$xfer" sql "SELECT SUM(finished_at - started_at) FROM attempts WHERE status = 'done'" --db bench.sqlite --csv | tail -1)
python3 - "$start" "$end" "$jobs" "$workers" <<'PY'
import sys
start, end, jobs, workers = float(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
wall = end - start
ideal = jobs / workers
print(f"| sweep wall time | {wall:.1f} s |")
print(f"| sum of job times / {workers} workers | {ideal:.1f} s |")
print(f"| orchestration overhead | {100 * (wall / ideal - 1):.1f}% |")
PY
rm -rf "$work"
