#!/usr/bin/env bash
# Wall time of experiments/full.yaml for one seed (XFER_SEEDS, default 0;
# e.g. XFER_SEEDS=0,1,2 for all of them), optionally with every budget divided
# by SCALE (iterations, checkpoint and curve cadence, evaluation points), in a
# scratch folder.
#   ./scripts/bench_full.sh          the real thing (hours on 2 cores)
#   ./scripts/bench_full.sh 10       a tenth of every budget
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
scale="${1:-1}"
source "$here/scripts/setup.sh"
cargo build --release --quiet --manifest-path "$here/Cargo.toml" --bins
# XFER_BIN runs another build (e.g. an older commit's) through the same measurement.
xfer="${XFER_BIN:-$here/target/release/xfer}"
work="$(mktemp -d)"
python3 - "$here/experiments/full.yaml" "$work/spec.yaml" "$scale" "$here" <<'PY'
import re, sys
text, scale = open(sys.argv[1]).read(), int(sys.argv[3])
# The spec's recordings are relative to experiments/.
text = text.replace("../recordings/", sys.argv[4] + "/recordings/")
def shrink(m):
    return f"{m.group(1)}{max(1, int(m.group(2)) // scale)}"
text = re.sub(r"((?:iterations|checkpoint_every|eval_every): )(\d+)", shrink, text)
# eval_at lists: every point divided, each kept once.
def points(m):
    kept = []
    for p in (int(x) // scale for x in m.group(2).split(",")):
        if p not in kept:
            kept.append(p)
    return f"{m.group(1)}[{', '.join(map(str, kept))}]"
text = re.sub(r"(eval_at: )\[([\d, ]+)\]", points, text)
open(sys.argv[2], "w").write(text)
PY
cd "$work"
start=$(date +%s)
if ! "$xfer" run spec.yaml --db bench.sqlite --seeds "${XFER_SEEDS:-0}" > /dev/null 2> run.log; then
  tail -20 run.log >&2
  exit 1
fi
end=$(date +%s)
jobs=$("$xfer" sql "SELECT ROUND(SUM(finished_at - started_at)) FROM attempts WHERE status = 'done'" --db bench.sqlite --csv | tail -1)
echo "| experiments/full.yaml at 1/$scale of every budget, seeds ${XFER_SEEDS:-0}: wall time | $((end - start)) s |"
echo "| sum of the jobs' own times | $jobs s |"
rm -rf "$work"
