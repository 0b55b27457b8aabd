#!/usr/bin/env bash
# Installs what is missing for xfer, then builds it: the Python environment
# (exact pins in scripts/requirements.txt) and the release binary.
#
# The environment lives in a cache outside the clone, keyed by the hash of the
# pins, so fresh clones on the same machine reuse it:
#   ${XFER_CACHE:-$HOME/.cache/xfer}/venv-<hash>
# and .venv in the repository is a symlink to it. Where the cache cannot be
# written, .venv is a real directory inside the clone. A half-built
# environment (no .complete marker) is thrown away and built again.
#
# Sourcing this file exports VIRTUAL_ENV and PATH so that cargo's build
# scripts (torch-sys with LIBTORCH_USE_PYTORCH=1, pyo3) find the right Python.
# Sourced, it leaves the caller's shell options alone; the wrappers that
# source it run with `set -euo pipefail` themselves.
if [ "${BASH_SOURCE[0]}" = "$0" ]; then set -euo pipefail; fi

xfer_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
req="$xfer_root/scripts/requirements.txt"
python_base="${XFER_PYTHON:-python3.11}"
command -v "$python_base" >/dev/null || python_base=python3

pins_hash="$( (grep -v '^#' "$req"; "$python_base" -c 'import sys; print(sys.version)') | sha256sum | cut -c1-16)"
cache="${XFER_CACHE:-$HOME/.cache/xfer}"
venv="$cache/venv-$pins_hash"
if ! mkdir -p "$cache" 2>/dev/null || [ ! -w "$cache" ]; then
  venv="$xfer_root/.venv-local"
fi

if [ ! -f "$venv/.complete" ]; then
  echo "xfer setup: installing the Python environment into $venv (about 5 GB, a few minutes)" >&2
  rm -rf "$venv"
  "$python_base" -m venv "$venv"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req"
  "$venv/bin/python" - <<'PY'
import torch, libsumo, sumo  # noqa: F401  (fails loudly if the install is broken)
assert torch.__version__.split("+")[0] == "2.13.0", torch.__version__
PY
  touch "$venv/.complete"
fi

# .venv in the clone always points at the environment in use.
if [ "$(readlink "$xfer_root/.venv" 2>/dev/null || true)" != "$venv" ]; then
  rm -rf "$xfer_root/.venv"
  ln -s "$venv" "$xfer_root/.venv"
fi

# The environment's own path, not the clone's .venv link: build scripts bake
# it into their outputs (libtorch's folder, site-packages), so it must be the
# same for every clone that shares the compiled dependencies below.
export VIRTUAL_ENV="$venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"

# Compiled dependencies, like the environment, live in the cache keyed by
# what they are built from (Cargo.lock, the toolchain, the environment), so a
# fresh clone compiles only xfer's own crates: target/release starts as a
# copy of them. Without the cache everything is compiled, as on any machine.
# `xfer_keep_build` (after a successful build) fills the cache once per key.
build_key="$( (cat "$xfer_root/Cargo.lock"; rustc -vV 2>/dev/null; echo "$venv") | sha256sum | cut -c1-16)"
build_cache="$cache/target-$build_key"
if [ ! -d "$xfer_root/target/release" ] && [ -f "$build_cache/.complete" ]; then
  echo "xfer setup: starting from the compiled dependencies in $build_cache" >&2
  mkdir -p "$xfer_root/target"
  cp -a "$build_cache/release" "$xfer_root/target/release"
  if [ -d "$build_cache/python" ] && [ ! -d "$xfer_root/target/python" ]; then
    cp -a "$build_cache/python" "$xfer_root/target/python"
  fi
fi

# Whether `xfer_keep_build` would fill the cache (none for this key yet).
xfer_build_cache_missing() {
  [ ! -f "$build_cache/.complete" ]
}

xfer_keep_build() {
  [ -f "$build_cache/.complete" ] || [ ! -d "$xfer_root/target/release" ] && return 0
  mkdir -p "$cache" 2>/dev/null && [ -w "$cache" ] || return 0
  echo "xfer setup: keeping the compiled dependencies in $build_cache for the next clone" >&2
  local tmp="$build_cache.tmp.$$"
  rm -rf "$tmp" && mkdir -p "$tmp"
  cp -a "$xfer_root/target/release" "$tmp/release"
  # The Gymnasium package's build (its own target folder, see test.sh).
  if [ -d "$xfer_root/target/python/release" ]; then
    mkdir -p "$tmp/python" && cp -a "$xfer_root/target/python/release" "$tmp/python/release"
  fi
  # xfer's own crates (and their tests and benches) are compiled in every clone.
  find "$tmp/release" "$tmp/python/release" -maxdepth 2 \( -name 'xfer*' -o -name 'libxfer*' \
    -o -name 'it-*' -o -name 'isa-*' -o -name 'sim-*' -o -name 'dqn-*' -o -name '_xfer*' \) \
    -exec rm -rf {} + 2>/dev/null || true
  rm -rf "$tmp/release/incremental" "$tmp/release/examples" "$tmp/python/release/maturin"
  touch "$tmp/.complete"
  # Only the newest key is kept: an older one is never used again.
  find "$cache" -maxdepth 1 -name 'target-*' ! -name "target-$build_key*" -exec rm -rf {} +
  mv -T "$tmp" "$build_cache" 2>/dev/null || rm -rf "$tmp"
}
