#!/usr/bin/env bash
# Wall time of the Section 5 spec that `xfer import interaction --spec`
# writes, on a map the project builds itself: the SUMO `left` task's network
# written as a lanelet2 map (tests/fixtures/sumo_to_lanelet2.py), with
# SECONDS_OF_TRACKS (default 300, INTERACTION's length) of `xfer record`
# tracks split in half, in a scratch folder. Prints SECTION5_WALL_S.
#   ./scripts/bench_section5.sh
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$here/scripts/setup.sh"
cargo build --release --quiet --manifest-path "$here/Cargo.toml" --bins
# XFER_BIN runs another build through the same measurement.
xfer="${XFER_BIN:-$here/target/release/xfer}"
work="$(mktemp -d)"
cd "$work"
export XFER_CACHE="$work/cache"
date -u; nproc; grep -m1 "model name" /proc/cpuinfo || true
"$xfer" record --out truth/left.yaml --seed 1 --seconds "${SECONDS_OF_TRACKS:-300}"
net="$(ls cache/nets/*/net.net.xml | head -1)"
"$VIRTUAL_ENV/bin/python" "$here/tests/fixtures/sumo_to_lanelet2.py" "$net" left.osm --ego-edge s_in
"$xfer" import interaction left.osm --approach left --tracks truth/left.csv --out imported --split 0.5 --spec imported/section5.yaml
start=$(date +%s)
"$xfer" run imported/section5.yaml --db section5.sqlite
echo "SECTION5_WALL_S $(( $(date +%s) - start ))"
"$xfer" report --db section5.sqlite --out report >/dev/null
echo "report: $work/report/report.md"
