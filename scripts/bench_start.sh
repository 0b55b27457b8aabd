#!/usr/bin/env bash
# Per-job fixed cost of a sweep: `xfer run` of benches/start.yaml (ten short
# jobs, one worker process each) RUNS times, each in a fresh folder; prints
# each run's wall and CPU seconds (the CPU of xfer and all its workers) and
# the medians. XFER_BIN times another build (an older commit's) the same way;
# run both in one session and compare the ratio.
#   ./scripts/bench_start.sh [RUNS]     (default 5)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$here/scripts/setup.sh"
cargo build --release --quiet --manifest-path "$here/Cargo.toml" --bin xfer
xfer="${XFER_BIN:-$here/target/release/xfer}"
runs="${1:-5}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
for i in $(seq 1 "$runs"); do
  mkdir "$work/$i" && cp "$here/benches/start.yaml" "$work/$i/spec.yaml"
  (cd "$work/$i" && /usr/bin/time -f '%e %U %S' -o ../time-$i "$xfer" run spec.yaml --db x.sqlite > /dev/null 2>&1)
  read -r wall user sys < "$work/time-$i"
  echo "run $i: wall $wall s, CPU $(echo "$user + $sys" | bc) s"
  echo "$wall $(echo "$user + $sys" | bc)" >> "$work/all"
done
python3 - "$work/all" <<'PY'
import statistics, sys
rows = [tuple(map(float, l.split())) for l in open(sys.argv[1])]
print(f"median of {len(rows)}: wall {statistics.median(r[0] for r in rows):.2f} s, "
      f"CPU {statistics.median(r[1] for r in rows):.2f} s (10 jobs)")
PY
