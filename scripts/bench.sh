#!/usr/bin/env bash
# Runs the benchmarks (cargo bench), installing what is missing first.
#   ./scripts/bench.sh            all benchmarks
#   ./scripts/bench.sh --bench sim
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$here/scripts/setup.sh"
cd "$here"
cargo bench "$@"
