"""Fixtures of the pytest suite: the workspace's binaries and a real sacd.

The network tests start the `sacd` binary of this repository as a child
process on a free loopback port and a namespace of their own, and talk to it
from this process through Zenoh: nothing is mocked. The binaries come from
`cargo test --workspace --release` (or `cargo build --release`), in
`target/release`, or from the directory `SAC_BIN_DIR` names.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
import uuid
from pathlib import Path
from typing import Iterator

import pytest

import sac

REPO = Path(__file__).resolve().parents[2]


def bin_path(name: str) -> Path:
    d = Path(os.environ.get("SAC_BIN_DIR", REPO / "target" / "release"))
    p = d / name
    if not p.exists():
        pytest.fail(f"{p} is not built: run `cargo test --workspace --release` first (or set SAC_BIN_DIR)")
    return p


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Daemon:
    """A sacd child process on loopback; killed when the test ends."""

    def __init__(self, extra: tuple[str, ...] = (), namespace: str | None = None):
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.namespace = namespace or "py" + uuid.uuid4().hex[:10]
        self.id = f"sacd-{self.namespace}-{self.port}" if namespace else "sacd-" + self.namespace
        self.proc = subprocess.Popen(
            [
                str(bin_path("sacd")),
                "--namespace",
                self.namespace,
                "--id",
                self.id,
                "--listen",
                self.endpoint,
                *extra,
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            env={**os.environ, "RUST_LOG": "warn"},
        )

    def client(self, **kw) -> sac.Client:
        c = sac.Client(self.endpoint, namespace=self.namespace, **kw)
        c.wait_for_server(timeout=15.0)
        return c

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.kill()


@pytest.fixture
def daemon() -> Iterator[Daemon]:
    d = Daemon()
    try:
        yield d
    finally:
        d.stop()


def paper_case(case: str) -> dict:
    """One case's row of `paper-cases --json` (the Rust in-process run)."""
    import json

    out = subprocess.run(
        [str(bin_path("paper-cases")), "--case", case, "--json", "--no-plots", "--no-csv"],
        check=True,
        capture_output=True,
        text=True,
        timeout=300,
    ).stdout
    (row,) = json.loads(out)
    return row


def actions_digest(actions) -> str:
    """The FNV-1a digest of every committed action's bits (u, tau, lambda) in
    order: the definition `paper-cases` prints (Trace::actions_digest),
    written again here so the comparison does not trust the package."""
    import struct

    h = 0xCBF29CE484222325
    for a in actions:
        if a.status not in ("applied", "terminal"):
            continue
        for v in [*a.u, a.tau, a.lambda_]:
            for b in struct.pack("<d", v):
                h ^= b
                h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return f"{h:016x}"


def wait_until(pred, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")
