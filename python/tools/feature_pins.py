"""Checks that the wheel build shares the workspace test build's artifacts.

`pip install ./python` builds the crate sac-python alone, so cargo resolves
features for its dependency tree only; `cargo test --workspace` unifies them
over every member and dev-dependency. A crate whose features differ between
the two is compiled twice, and with it everything above it (zenoh: minutes).
python/Cargo.toml pins the features that would differ; this script lists any
crate that still differs and exits 1, naming the pin to add.

Run from the repository root: python3 python/tools/feature_pins.py
"""

from __future__ import annotations

import subprocess
import sys


def features(*args: str) -> dict[str, set[str]]:
    out = subprocess.run(
        ["cargo", "tree", "--locked", *args, "--prefix", "none", "--format", "{p}|{f}", "--no-dedupe"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    found: dict[str, set[str]] = {}
    for line in out.splitlines():
        if "|" not in line:
            continue
        pkg, feats = line.split("|", 1)
        pkg = pkg.replace(" (*)", "").strip()
        found.setdefault(pkg, set()).update(f for f in feats.split(",") if f)
    return found


def main() -> int:
    workspace = features("--workspace", "-e", "normal,build,dev")
    wheel = features("-p", "sac-python", "-e", "normal,build")
    drift = [
        (pkg, sorted(workspace[pkg] - feats))
        for pkg, feats in sorted(wheel.items())
        if pkg in workspace and workspace[pkg] != feats
    ]
    if not drift:
        print("feature pins: the wheel build resolves the workspace's features")
        return 0
    print("feature pins: the wheel build would recompile these crates (add them to python/Cargo.toml):")
    for pkg, missing in drift:
        print(f"  {pkg}: features {missing}")
    return 1


if __name__ == "__main__":
    sys.exit(main())
