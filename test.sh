#!/usr/bin/env bash
# Runs the whole test suite, installing what is missing first.
#   ./test.sh
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
# Each phase's wall time is printed as it ends ("xfer test: lints 48 s"), so
# that a slow suite says where its time went.
t_start=$SECONDS
t_phase=$SECONDS
phase() {
    echo "xfer test: $1 $((SECONDS - t_phase)) s" >&2
    t_phase=$SECONDS
}
source "$here/scripts/setup.sh"
cd "$here"
# The tests' own Python packages (rliable, the reference for the report's
# second analysis), exact pins, added to the environment once per pin set.
test_req="$here/scripts/requirements-test.txt"
test_mark="$VIRTUAL_ENV/.complete-test-$(grep -v '^#' "$test_req" | sha256sum | cut -c1-16)"
if [ ! -f "$test_mark" ]; then
    echo "xfer: installing the tests' Python packages (scripts/requirements-test.txt)" >&2
    "$VIRTUAL_ENV/bin/python" -m pip install --quiet --disable-pip-version-check -r "$test_req"
    touch "$test_mark"
fi
# The report test opens the HTML in Debian's headless Chromium.
if ! command -v chromium >/dev/null 2>&1; then
    echo "xfer: installing chromium for the report test (apt-get)" >&2
    sudo_=""; [ "$(id -u)" = 0 ] || sudo_="sudo"
    $sudo_ apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo_ apt-get install -y -qq chromium >/dev/null
fi
# The cluster tests start a private Slurm cluster from Debian's packages.
"$here/scripts/slurm_cluster.sh" install
# The store tests start a private PostgreSQL server from Debian's package.
"$here/scripts/postgres_server.sh" install
phase "set-up (Python environment, test packages, chromium, Slurm, PostgreSQL)"
# Formatting (rustfmt.toml) and lints are part of passing, in both crates.
cargo fmt --all --check
# Lints cover every target, the benches included (so they cannot rot unseen).
cargo clippy --release --workspace --all-targets --quiet -- -D warnings
# The core crate builds without libtorch and Python: nothing in its tree may
# be tch, torch-sys or pyo3.
if cargo tree -p xfer-core -e normal --prefix none | grep -E '^(tch|torch-sys|pyo3[a-z0-9-]*) '; then
    echo "xfer: xfer-core must not depend on tch, torch-sys or pyo3" >&2
    exit 1
fi
# The simulators build without libtorch, so the Gymnasium package (python/)
# built on them does not link it.
for crate in xfer-sim xfer-gym; do
    if cargo tree -p "$crate" -e normal --prefix none | grep -E '^(tch|torch-sys) '; then
        echo "xfer: $crate must not depend on tch or torch-sys" >&2
        exit 1
    fi
done
# The Gymnasium package compiles the simulators and the core's simulation
# vocabulary only (xfer-core without its `engine` feature): no store, planner,
# sweep, report or progress bar. maturin selects the package as `-p` does, so
# its build resolves the same features as this tree.
engine_only='^(sqlx|tokio|resvg|petgraph|rayon|indicatif) '
if ! gym_tree="$(cargo tree -p xfer-gym -e normal --prefix none)"; then
    echo "xfer: cargo tree -p xfer-gym failed" >&2
    exit 1
fi
if grep -E "$engine_only" <<<"$gym_tree" | awk '{print "  " $1 " " $2}' | sort -u | grep .; then
    echo "xfer: xfer-gym must not depend on sqlx, tokio, resvg, petgraph, rayon or indicatif" >&2
    echo "  (hint: take xfer-core with default-features = false; its feature \`engine\` brings them)" >&2
    exit 1
fi
# And the core builds, lint-free, without that feature, as the simulators
# take it.
cargo clippy --release -p xfer-core --no-default-features --all-targets --quiet -- -D warnings
phase "formatting, lints and dependency checks"
# Everything the tests run, the binary included, is compiled here. The tests'
# dev-dependencies turn on features of some shared ones (bitflags' `std`),
# so `./xfer`'s own build (without them) needs a second set of compiled
# dependencies: made only when the cache (scripts/setup.sh) is about to be
# filled, so that it holds both.
if xfer_build_cache_missing; then
    cargo build --release --bins --quiet
fi
cargo test --release --workspace --no-run --quiet
phase "build (the binary and the tests)"
# The Gymnasium package (python/): a wheel built by maturin, compiled in its
# own target folder (the extension's pyo3 is configured apart from the
# engine's, so sharing target/ would rebuild both every time), left in
# target/wheels/ for users to keep (python/README.md), and installed into the
# environment from there. Then the same wheel goes into a fresh environment
# with no Rust toolchain on PATH, its dependencies lent from this one.
if [ "$#" -eq 0 ]; then
    rm -f "$here"/target/wheels/xfer_gym-*.whl
    if ! CARGO_TARGET_DIR="$here/target/python" maturin build --release --quiet \
        -m python/Cargo.toml -i "$VIRTUAL_ENV/bin/python" --out "$here/target/wheels" >&2; then
        echo "xfer: maturin could not build the Gymnasium package's wheel" >&2
        exit 1
    fi
    wheels=("$here"/target/wheels/xfer_gym-*.whl)
    if [ "${#wheels[@]}" -ne 1 ] || [ ! -f "${wheels[0]}" ]; then
        echo "xfer: expected one wheel in target/wheels/, found: ${wheels[*]}" >&2
        exit 1
    fi
    "$VIRTUAL_ENV/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps \
        --force-reinstall "${wheels[0]}"
    "$here/scripts/check_wheel.sh" "${wheels[0]}"
    phase "the Gymnasium wheel (build, install, check in a fresh environment)"
fi
xfer_keep_build
# Fault tests that cannot be set up here (no permission to mount a tmpfs,
# say) are counted in target/tmp/skipped-faults.txt and listed at the end.
skipped="$here/target/tmp/skipped-faults.txt"
rm -f "$skipped"
status=0
# cargo-nextest (on these machines) runs every test in its own process and
# prints each one's time; cargo test otherwise. Busy tests take one slot per
# core, and the tests that wait on Slurm or PostgreSQL the two slots beyond
# (.config/nextest.toml).
if cargo nextest --version >/dev/null 2>&1; then
    cargo nextest run --release --workspace --no-fail-fast \
        --test-threads "$(( $(nproc) + 2 ))" "$@" || status=$?
else
    cargo test --release --workspace --no-fail-fast "$@" || status=$?
fi
phase "the Rust tests"
# Then the Gymnasium package's tests, against the binary built above. Only
# with no test filter.
if [ "$#" -eq 0 ]; then
    "$VIRTUAL_ENV/bin/python" -m pytest -q -p no:cacheprovider python/tests || status=$?
    phase "the Gymnasium package's tests"
fi
echo "xfer test: all $((SECONDS - t_start)) s" >&2
if [ -s "$skipped" ]; then
    echo "xfer: $(wc -l < "$skipped") fault test(s) could not be set up on this machine (counted, not passed):" >&2
    sed 's/^/  /' "$skipped" >&2
fi
exit "$status"
