#!/usr/bin/env bash
# Per-job fixed cost of a sweep: `xfer run` of benches/start.yaml (ten short
# jobs on two serving worker processes) RUNS times, each in a fresh folder; prints
# each run's wall and CPU seconds (the CPU of xfer and all its workers) and
# the medians. XFER_BASE=path/to/an/older/xfer runs that build too, alternating
# with this one run by run, and prints the ratio of the medians (one run of
# the script, so the two builds see the same machine).
#   ./scripts/bench_start.sh [RUNS]     (default 5)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$here/scripts/setup.sh"
cargo build --release --quiet --manifest-path "$here/Cargo.toml" --bins
builds=("$here/target/release/xfer")
[ -n "${XFER_BASE:-}" ] && builds=("$XFER_BASE" "${builds[@]}")
runs="${1:-5}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
for i in $(seq 1 "$runs"); do
  for b in "${!builds[@]}"; do
    dir="$work/$b-$i"
    mkdir "$dir" && cp "$here/benches/start.yaml" "$dir/spec.yaml"
    (cd "$dir" && /usr/bin/time -f '%e %U %S' -o time "${builds[$b]}" run spec.yaml --db x.sqlite > /dev/null 2>&1)
    read -r wall user sys < "$dir/time"
    echo "$b $wall $(echo "$user + $sys" | bc)" >> "$work/all"
    echo "run $i, ${builds[$b]}: wall $wall s, CPU $(echo "$user + $sys" | bc) s"
  done
done
python3 - "$work/all" "${builds[@]}" <<'PY'
import statistics, sys
rows = [l.split() for l in open(sys.argv[1])]
builds = sys.argv[2:]
med = []
for b, path in enumerate(builds):
    mine = [(float(w), float(c)) for k, w, c in rows if int(k) == b]
    wall, cpu = statistics.median(r[0] for r in mine), statistics.median(r[1] for r in mine)
    med.append((wall, cpu))
    print(f"{path}: median of {len(mine)}: wall {wall:.2f} s, CPU {cpu:.2f} s (10 jobs)")
if len(med) == 2:
    print(f"this build / XFER_BASE: wall {med[1][0] / med[0][0]:.2f}x, CPU {med[1][1] / med[0][1]:.2f}x")
PY
