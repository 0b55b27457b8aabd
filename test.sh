#!/usr/bin/env bash
# Runs the whole test suite, installing what is missing first.
#   ./test.sh
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/scripts/setup.sh"
cd "$here"
cargo build --release --bins --quiet
cargo test --release "$@"
