#!/usr/bin/env bash
# The DQN quality bar: trains every task from scratch for 25k iterations
# (two runs at a time on 2 cores), then evaluates each final network greedily
# and the TTC baseline on the same 1000 evaluation episodes (seed 0).
#   ./scripts/quality.sh [OUT_DIR]      (default: runs/quality; ~25 minutes here)
#   XFER_BIN=path/to/xfer ./scripts/quality.sh …   (that binary, not a fresh build)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="${1:-$here/runs/quality}"
if [ -n "${XFER_BIN:-}" ]; then
  xfer="$XFER_BIN"
else
  source "$here/scripts/setup.sh"
  cargo build --release --quiet --manifest-path "$here/Cargo.toml" --bins
  xfer="$here/target/release/xfer"
fi
mkdir -p "$out"
train() {
  "$xfer" train "$1" --iterations 25000 --seed 0 --out "$out/$1" \
    --eval-every 1000 --eval-episodes 200 --checkpoint-every 5000 > "$out/$1.log" 2>&1
}
(train right; train left2; train challenge) &
(train left; train forward) &
wait
printf '| task | DQN success | DQN collision | DQN timeout | TTC success | TTC collision | TTC timeout |\n|---|---|---|---|---|---|---|\n'
for task in right left left2 forward challenge; do
  dqn=$("$xfer" eval "$out/$task/iter-000025000.ckpt" "$task" --episodes 1000 --seed 0)
  ttc=$("$xfer" sim "$task" --policy ttc --episodes 1000 --seed 0)
  rate() { echo "$1" | awk -v k="$2" '$1 == k { $1 = ""; sub(/^ +/, ""); sub(/ +\(.*$/, ""); gsub(/  +/, " "); print }'; }
  printf '| %s | %s | %s | %s | %s | %s | %s |\n' "$task" \
    "$(rate "$dqn" success)" "$(rate "$dqn" collision)" "$(rate "$dqn" timeout)" \
    "$(rate "$ttc" success)" "$(rate "$ttc" collision)" "$(rate "$ttc" timeout)"
done
