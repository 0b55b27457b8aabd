#!/usr/bin/env bash
# Checks that a wheel of the Gymnasium package installs and plays where no
# Rust toolchain is: a fresh virtual environment of the same Python, with
# PATH=/usr/bin:/bin, pip offline (--no-index) and the wheel alone
# (--no-deps). Its dependencies (gymnasium, numpy, SUMO) are lent from the
# environment in $VIRTUAL_ENV through a .pth file that comes after the fresh
# environment's own site-packages, so the xfer_gym imported is the wheel's.
# Then one episode of xfer/recorded-v0 on the shipped recording. ./test.sh
# runs it on the wheel it leaves in target/wheels/.
#   scripts/check_wheel.sh target/wheels/xfer_gym-*.whl
set -euo pipefail
wheel="${1:?usage: $0 WHEEL}"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
: "${VIRTUAL_ENV:?source scripts/setup.sh first (its environment lends the wheel its dependencies)}"
bare=(env -i PATH=/usr/bin:/bin HOME="$HOME" LANG=C.UTF-8)
if "${bare[@]}" sh -c 'command -v cargo || command -v rustc' >/dev/null; then
    echo "xfer: a Rust toolchain is on /usr/bin:/bin; the wheel check cannot show it installs without one" >&2
    exit 1
fi
base="$("$VIRTUAL_ENV/bin/python" -c 'import sys; print(sys._base_executable)')"
lent="$("$VIRTUAL_ENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
fresh="$here/target/tmp/wheel-venv"
rm -rf "$fresh"
mkdir -p "$(dirname "$fresh")"
"${bare[@]}" "$base" -m venv "$fresh"
if ! "${bare[@]}" "$fresh/bin/python" -m pip install --quiet --disable-pip-version-check \
    --no-index --no-deps "$wheel"; then
    echo "xfer: the wheel $wheel does not install into a fresh environment without cargo" >&2
    exit 1
fi
own="$("$fresh/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
echo "$lent" >"$own/xfer-lent-dependencies.pth"
# One episode of xfer/recorded-v0, with the xfer_gym the wheel installed.
smoke='
import sys

import gymnasium
import xfer_gym

assert xfer_gym.__file__.startswith(sys.prefix), f"xfer_gym imported from {xfer_gym.__file__}"
env = gymnasium.make("xfer/recorded-v0", path=sys.argv[1])
obs, _ = env.reset(seed=0)
assert env.observation_space.contains(obs)
done = False
while not done:
    obs, _, terminated, truncated, _ = env.step(1)
    done = terminated or truncated
env.close()
'
if ! "${bare[@]}" "$fresh/bin/python" -c "$smoke" "$here/recordings/synthetic-left/train.yaml"; then
    echo "xfer: the wheel $wheel installs into a fresh environment but does not play xfer/recorded-v0" >&2
    exit 1
fi
rm -rf "$fresh"
