"""A session recorded by sacd, read back by an independent MCAP reader (the
`mcap` package, not this project's code): every state sent and every action
received is in the file, decodable from the schemas the file carries."""

from __future__ import annotations

import json
import struct
import time
from pathlib import Path

import sac
from conftest import Daemon

# The independent reader (pip install mcap; CI installs it with pytest).
import mcap.reader as mcap_reader  # noqa: E402


def bits(v: float) -> bytes:
    return struct.pack("<d", v)


def read(path: Path):
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f)
        header = reader.get_header()
        out = []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            json.loads(schema.data)  # every schema is JSON Schema text
            out.append((channel.topic, json.loads(message.data)))
        return header, out


def test_a_recorded_session_reads_back_whole_with_the_mcap_package(tmp_path):
    d = Daemon(("--record-dir", str(tmp_path)))
    try:
        with d.client() as client:
            s = client.create("cart-pendulum-reduced", "paper-1khz", {"server.adapt_t_calc": False}, record=True)
            plant = sac.Plant("cart-pendulum-reduced", "paper-1khz")
            schedule = sac.ActionSchedule(s.nu)
            sent, got = [], []
            for k in range(600):
                t = k * 0.001
                if k == 300:
                    s.update({"cost.r": [0.4]})
                x = list(plant.x)
                a = s.step(t, x, plant.q)
                sent.append((k + 1, t, x))
                got.append(a)
                schedule.insert(a, t)
                plant.advance((k + 1) * 0.001, schedule=schedule)
            rec = s.status()["recording"]
            assert rec["error"] is None and rec["dropped"] == 0
            path = Path(rec["path"])
            assert path.parent == tmp_path
            s.close()
        # The session's end closes the file (on the recorder's thread).
        deadline = time.monotonic() + 15
        while True:
            data = path.read_bytes()
            if data.endswith(b"\x89MCAP0\r\n"):
                break
            assert time.monotonic() < deadline, "the recording was not finished"
            time.sleep(0.05)
    finally:
        d.stop()

    header, msgs = read(path)
    assert header.profile == "sac"
    topics = [t for t, _ in msgs]
    assert topics[0] == "/sac/session" and topics[-1] == "/sac/end"
    session = msgs[0][1]
    assert session["format"] == "sac-recording/1"
    assert session["model"] == "cart-pendulum-reduced" and session["preset"] == "paper-1khz"
    assert session["request"]["overrides"] == [{"key": "server.adapt_t_calc", "value": False}]

    states = [m for t, m in msgs if t == "/sac/state"]
    assert [(m["seq"], m["t"], m["x"]) for m in states] == sent  # every state, exactly
    actions = [m for t, m in msgs if t == "/sac/action"]
    assert len(actions) == len(got)
    for m, a in zip(actions, got):
        assert m["seq"] == a.seq and m["status"] == a.status
        # (An action without a control has u None in Python, [] on the wire.)
        assert [bits(v) for v in m["u"]] == [bits(v) for v in (a.u if a.u is not None else [])]
        assert bits(m["tau"]) == bits(a.tau) and bits(m["lambda"]) == bits(a.lambda_)
        assert m["latency_us"] > 0 and m["published_ns"] > 0
    updates = [m for t, m in msgs if t == "/sac/update"]
    assert len(updates) == 1 and updates[0]["overrides"] == [{"key": "cost.r", "value": [0.4]}]
    # The update lands between the 300th and 301st steps, where it took effect.
    i = topics.index("/sac/update")
    before = [m["seq"] for t, m in msgs[:i] if t == "/sac/action"]
    assert before[-1] == 300
    end = msgs[-1][1]
    assert end["reason"] == "closed by its client" and end["dropped"] == 0
    assert end["counters"]["actions"] == 600


def test_a_sac_plant_run_recorded_by_sacd_is_whole_for_the_mcap_package_and_replays(tmp_path):
    import subprocess

    from conftest import bin_path

    d = Daemon(("--record-dir", str(tmp_path)))
    try:
        with d.client():
            pass  # waits until the daemon answers
        out = subprocess.run(
            [str(bin_path("sac-plant")), "--connect", d.endpoint, "--namespace", d.namespace,
             "--case", "cp-1khz", "--duration", "1", "--record", "--no-files", "--json"],
            capture_output=True, text=True, timeout=120,
        )
        (summary,) = json.loads(out.stdout)
        path = tmp_path / f"{summary['session']}.mcap"
        deadline = time.monotonic() + 15
        while not (path.exists() and path.read_bytes().endswith(b"\x89MCAP0\r\n")):
            assert time.monotonic() < deadline, f"no finished recording at {path}"
            time.sleep(0.05)
    finally:
        d.stop()

    header, msgs = read(path)
    states = [m for t, m in msgs if t == "/sac/state"]
    actions = [m for t, m in msgs if t == "/sac/action"]
    assert len(states) == summary["steps"] and len(actions) == summary["steps"]
    assert {a["seq"] for a in actions} == {s["seq"] for s in states}
    schema = json.loads(next(s for s in read_schemas(path) if s.name == "sac.ActionRecord").data)
    for a in actions:
        assert set(schema["required"]) <= set(a), a
    # And the project's own replay agrees, bit for bit.
    replay = subprocess.run([str(bin_path("sac")), "replay", str(path)], capture_output=True, text=True, timeout=120)
    assert replay.returncode == 0, replay.stdout + replay.stderr
    assert "every action is bit-identical" in replay.stdout


def read_schemas(path: Path):
    with open(path, "rb") as f:
        summary = mcap_reader.make_reader(f).get_summary()
        return list(summary.schemas.values())
