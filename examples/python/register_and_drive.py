"""Register a model file on a running sacd and swing up its cart-pole, from Python.

Speaks the wire of docs/protocol.md directly (no SDK): registers
examples/models/cart-pole.json5 on the server (section 8.4 of the protocol),
creates a session on it, then simulates the cart-pole here with its own
equations (the same as the file's) in lockstep: send the state, wait for the
action, apply the schedule for one sample time, repeat.

    pip install "eclipse-zenoh==1.10.*"
    python3 register_and_drive.py --connect tcp/127.0.0.1:7447 [--namespace sac]

Exit status 0 when the pole ends balanced (|theta| < 0.1 rad, wrapped).
"""

import argparse
import hashlib
import hmac
import json
import math
import os
import struct
import sys
import threading

import zenoh

BINCODE = zenoh.Encoding("application/x-sac-bincode;v3")
JSON = zenoh.Encoding.APPLICATION_JSON


def pack_state(seq, t, x, q=0):
    return struct.pack(f"<QdQ{len(x)}dH", seq, t, len(x), *x, q)


def unpack_action(b):
    seq, t0, status, m = struct.unpack_from("<QdIQ", b, 0)
    u = list(struct.unpack_from(f"<{m}d", b, 28))
    tau, lam = struct.unpack_from("<2d", b, 28 + 8 * m)
    return seq, u, tau, lam


def tag(key, key_expr, payload):
    msg = b"sac-mac-v2\0" + key_expr.encode() + b"\0" + payload
    return hmac.new(key, msg, hashlib.sha256).digest()[:16]


def query(z, key, payload=None, session_key=None):
    body = None if payload is None else json.dumps(payload).encode()
    kw = {} if body is None else dict(payload=body, encoding=JSON)
    if session_key is not None:
        kw["attachment"] = tag(session_key, key, body)
    for reply in z.get(key, timeout=10.0, **kw):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_bytes())
        raise RuntimeError(json.loads(reply.err.payload.to_bytes()))
    raise TimeoutError(key)


# The cart-pole of examples/models/cart-pole.json5, with its default parameters.
M_C, M_P, L, G = 1.0, 0.1, 0.5, 9.8


def f(x, F):
    _, x_dot, th, th_dot = x
    s, c = math.sin(th), math.cos(th)
    total = M_C + M_P
    push = (F + M_P * L * th_dot ** 2 * s) / total
    th_ddot = (G * s - c * push) / (L * (4.0 / 3.0 - M_P * c ** 2 / total))
    return [x_dot, push - M_P * L * th_ddot * c / total, th_dot, th_ddot]


def rk4(x, F, h):
    k1 = f(x, F)
    k2 = f([a + 0.5 * h * b for a, b in zip(x, k1)], F)
    k3 = f([a + 0.5 * h * b for a, b in zip(x, k2)], F)
    k4 = f([a + h * b for a, b in zip(x, k3)], F)
    return [a + h / 6.0 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447")
    ap.add_argument("--namespace", default="sac")
    ap.add_argument("--model", default=os.path.join(os.path.dirname(__file__), "..", "models", "cart-pole.json5"))
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    ns, client = args.namespace, "py-plant"

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as z:
        token = z.liveliness().declare_token(f"{ns}/alive/cli/{client}")
        servers = []
        for _ in range(50):
            servers = [str(r.ok.key_expr).rsplit("/", 1)[1]
                       for r in z.liveliness().get(f"{ns}/alive/srv/*", timeout=0.5) if r.ok]
            if servers:
                break
        if not servers:
            print("no server", file=sys.stderr)
            return 2
        server = servers[0]

        # 1. Register the model file (it may already be there from an earlier run).
        text = open(args.model).read()
        try:
            info = query(z, f"{ns}/srv/{server}/model", {"register": {"version": 4, "text": text}})
            print("registered", info["name"], "origin", info["origin"], "presets", [p["name"] for p in info["presets"]])
        except RuntimeError as e:
            if e.args[0].get("code") != "model_exists":
                raise
            print("already registered:", e.args[0]["message"])

        # 2. A session on it, lockstep: t_calc stays the preset's.
        info = query(z, f"{ns}/srv/{server}/create", {
            "version": 4, "model": "cart-pole", "preset": "swing-up", "client": client,
            "overrides": [{"key": "server.adapt_t_calc", "value": False}],
        })
        keys, secret = info["keys"], bytes.fromhex(info["owner"])
        ts = next(p["value"] for p in info["params"] if p["key"] == "sac.sample_time")
        actions, arrived = {}, threading.Condition()

        def on_action(sample):
            raw = sample.payload.to_bytes()
            att = sample.attachment
            if att is None or not hmac.compare_digest(att.to_bytes(), tag(secret, keys["action"], raw)):
                return
            seq, u, tau, lam = unpack_action(raw)
            with arrived:
                actions[seq] = (u, tau, lam)
                arrived.notify_all()

        sub = z.declare_subscriber(keys["action"], on_action)
        pub = z.declare_publisher(keys["state"], encoding=BINCODE, congestion_control=zenoh.CongestionControl.BLOCK)

        # 3. Lockstep: the schedule holds actions (start, end, u); newest wins, zero elsewhere.
        x, t, h = [0.0, 0.0, math.pi, 0.0], 0.0, 0.001
        schedule = []
        steps = int(round(args.seconds / ts))
        for seq in range(1, steps + 1):
            state = pack_state(seq, t, x)
            pub.put(state, attachment=tag(secret, keys["state"], state))
            with arrived:
                if not arrived.wait_for(lambda: seq in actions, timeout=10.0):
                    print("no action for seq", seq, file=sys.stderr)
                    return 1
                u, tau, lam = actions.pop(seq)
            if u:
                schedule.append((tau - 0.5 * lam, tau + 0.5 * lam, u[0]))
            for _ in range(int(round(ts / h))):
                F = next((v for a, b, v in reversed(schedule) if a <= t < b), 0.0)
                x = rk4(x, F, h)
                t += h
            schedule = [s for s in schedule if s[1] > t]
        theta = math.atan2(math.sin(x[2]), math.cos(x[2]))
        print(f"after {t:.2f} s: x = {x[0]:.3f} m, theta = {theta:.4f} rad")
        query(z, keys["control"], "close", secret)
        sub.undeclare()
        token.undeclare()
        return 0 if abs(theta) < 0.1 else 1


if __name__ == "__main__":
    sys.exit(main())
