#!/usr/bin/env bash
# The cost of the Gymnasium boundary, in one run: decisions per second of
# `xfer sim` (random policy), of xfer_gym's environment in one process, of
# Gymnasium's AsyncVectorEnv at 1, 2 and 4 processes, and of highway-env's
# intersection-v0, all with random actions on one task. Prints a table.
#   ./scripts/bench_gym.sh [TASK] [DECISIONS]      (default: right 20000)
# xfer_gym is built and installed into the project's environment
# (pip install ./python); highway-env, pinned in scripts/requirements-bench-gym.txt,
# goes into a throwaway environment of its own (target/bench-gym-venv).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$here/scripts/setup.sh"
cd "$here"
task="${1:-right}"
n="${2:-20000}"
cargo build --release --bins --quiet
CARGO_TARGET_DIR="$here/target/python" python -m pip install --quiet --disable-pip-version-check \
    --no-build-isolation ./python
bench_venv="$here/target/bench-gym-venv"
bench_req="$here/scripts/requirements-bench-gym.txt"
if [ ! -f "$bench_venv/.complete-$(sha256sum < "$bench_req" | cut -c1-16)" ]; then
    rm -rf "$bench_venv"
    "${XFER_PYTHON:-python3.11}" -m venv "$bench_venv"
    "$bench_venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$bench_req"
    touch "$bench_venv/.complete-$(sha256sum < "$bench_req" | cut -c1-16)"
fi

echo "$(date -u +%F\ %H:%M) UTC, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')," \
     "family $(grep -m1 'cpu family' /proc/cpuinfo | cut -d: -f2 | tr -d ' ')" \
     "model $(grep -m1 '^model\s' /proc/cpuinfo | cut -d: -f2 | tr -d ' '), $(nproc) cores," \
     "load $(cut -d' ' -f1-3 /proc/loadavg), commit $(git rev-parse --short HEAD)"
row() { printf '%-42s %9s %8s %12s\n' "$@"; }
rate() { python3 -c "import sys; d, s = map(float, sys.argv[1:]); print(f'{d:.0f} {s:.2f} {d / s:.0f}')" "$@"; }
row "what ($task, random actions)" decisions seconds decisions/s

# xfer sim: its own decision count, timed from outside, so SUMO's start and
# the network (cached after the first run) are included; the Python rows
# time their steps only, after the first reset.
episodes=$((n / 4))
start=$(date +%s.%N)
out="$(./target/release/xfer sim "$task" --policy random --episodes "$episodes" --seed 0)"
end=$(date +%s.%N)
per_episode="$(sed -n 's/.*decisions per episode *//p' <<<"$out")"
read -r d s r < <(rate "$(python3 -c "print($episodes * $per_episode)")" "$(python3 -c "print($end - $start)")")
row "xfer sim (SUMO start included)" "$d" "$s" "$r"

read -r d s < <(python scripts/bench_gym.py gym "$task" "$n")
read -r d s r < <(rate "$d" "$s")
row "xfer_gym, one process" "$d" "$s" "$r"
for k in 1 2 4; do
    read -r d s < <(python scripts/bench_gym.py vector "$task" "$n" "$k")
    read -r d s r < <(rate "$d" "$s")
    row "xfer_gym, AsyncVectorEnv $k env(s)" "$d" "$s" "$r"
done
hn=$((n / 100))
read -r d s < <("$bench_venv/bin/python" scripts/bench_gym.py highway "$hn")
read -r d s r < <(rate "$d" "$s")
row "highway-env intersection-v0, one process" "$d" "$s" "$r"
