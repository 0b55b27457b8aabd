"""Shared pieces of the Gymnasium package's tests: the `xfer` binary they
compare with, and the repository's shipped recording."""

import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
RECORDING = REPO / "recordings" / "synthetic-left" / "train.yaml"


def xfer_binary() -> Path:
    """The built `xfer` binary: $XFER_BIN, else target/release/xfer."""
    path = Path(os.environ.get("XFER_BIN", REPO / "target" / "release" / "xfer"))
    if not path.is_file():
        pytest.fail(f"no xfer binary at {path} (hint: cargo build --release, or set XFER_BIN)")
    return path


def xfer_sim_episodes(task, policy, episodes, seed, tmp_path, settings=()):
    """`xfer sim`'s episodes, one dict per row of its --episodes-csv."""
    out = tmp_path / f"{Path(str(task)).stem}-{policy}-{seed}.csv"
    cmd = [str(xfer_binary()), "sim", str(task), "--policy", policy,
           "--episodes", str(episodes), "--seed", str(seed), "--episodes-csv", str(out)]
    for s in settings:
        cmd += ["--set", s]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    lines = out.read_text().splitlines()
    header = lines[0].split(",")
    return [dict(zip(header, line.split(","))) for line in lines[1:]]
