"""Checks that the wheel build shares the workspace test build's artifacts.

`pip install ./python` builds the crate sac-python alone, so cargo resolves
features for its dependency tree only; `cargo test --workspace` unifies them
over every member and dev-dependency. A crate whose features differ between
the two is compiled twice, and with it everything above it (zenoh: minutes).
python/Cargo.toml pins the features that would differ; this script lists any
crate the wheel would build with a feature set the workspace build did not
(per kind of build: a crate of build scripts and proc macros is built apart
from the library's) and exits 1, naming it.

Run from the repository root: python3 python/tools/feature_pins.py
"""

from __future__ import annotations

import subprocess
import sys


def variants(*args: str) -> dict[str, set[frozenset[str]]]:
    """Each package's feature sets, one per way it is built: a crate used by
    build scripts or proc macros (the host) and by the library (the target)
    can be built twice, with different features."""
    out = subprocess.run(
        ["cargo", "tree", "--locked", *args, "--prefix", "none", "--format", "{p}|{f}", "--no-dedupe"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    found: dict[str, set[frozenset[str]]] = {}
    for line in out.splitlines():
        if "|" not in line:
            continue
        pkg, feats = line.split("|", 1)
        pkg = pkg.replace(" (*)", "").strip()
        found.setdefault(pkg, set()).add(frozenset(f for f in feats.split(",") if f))
    return found


def main() -> int:
    workspace = variants("--workspace", "-e", "normal,build,dev")
    wheel = variants("-p", "sac-python", "-e", "normal,build")
    # Every way the wheel builds a crate must be one the workspace built.
    drift = [
        (pkg, sorted(feats))
        for pkg, sets in sorted(wheel.items())
        if pkg in workspace
        for feats in sets
        if feats not in workspace[pkg]
    ]
    if not drift:
        print("feature pins: the wheel build resolves the workspace's features")
        return 0
    print("feature pins: the wheel build would recompile these crates (pin them in python/Cargo.toml,")
    print("as [dependencies] for the library's side, [build-dependencies] for build scripts and proc macros):")
    for pkg, feats in drift:
        have = " or ".join(str(sorted(f)) for f in sorted(workspace[pkg], key=sorted))
        print(f"  {pkg}: the wheel builds it with {feats}, the workspace with {have}")
    return 1


if __name__ == "__main__":
    sys.exit(main())
