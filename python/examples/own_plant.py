"""A plant of your own, simulated in Python, controlled by sacd over the network.

The plant is a torque-limited pendulum integrated here with a plain RK4 in
NumPy, with Coulomb friction at the pivot that the controller's model does
not know. The controller's model is the model file
examples/models/pendulum.json5, sent inline with the create request: the
daemon has never heard of it. States are published as the plant runs;
actions arrive on their own and go into an ActionSchedule, which answers
"what torque now" at every integration step (the protocol's window rules).

Start a daemon first (`sacd`), then:

    python python/examples/own_plant.py [--endpoint tcp/127.0.0.1:7447] [--real-time]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

import sac

MODEL = Path(__file__).resolve().parents[2] / "examples" / "models" / "pendulum.json5"

# The true plant: what the model file says, plus Coulomb friction.
M, L, B, G, COULOMB = 1.0, 1.0, 0.05, 9.81, 0.05


def f(x: np.ndarray, tau: float) -> np.ndarray:
    theta, omega = x
    friction = B * omega + COULOMB * math.tanh(omega / 0.01)
    return np.array([omega, (M * G * L * math.sin(theta) - friction + tau) / (M * L * L)])


def rk4(x: np.ndarray, tau: float, h: float) -> np.ndarray:
    k1 = f(x, tau)
    k2 = f(x + 0.5 * h * k1, tau)
    k3 = f(x + 0.5 * h * k2, tau)
    k4 = f(x + h * k3, tau)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--endpoint", default="tcp/127.0.0.1:7447", help="the daemon's Zenoh endpoint")
    ap.add_argument("--namespace", default="sac", help="the daemon's namespace (default sac)")
    ap.add_argument("--seconds", type=float, default=8.0, help="plant time to simulate (default 8)")
    ap.add_argument("--real-time", action="store_true", help="pace the plant on the wall clock")
    args = ap.parse_args()

    text = MODEL.read_text()
    with sac.Client(args.endpoint, namespace=args.namespace) as client:
        client.wait_for_server(timeout=10.0)
        with client.create("pendulum", "swing-up", model_text=text) as session:
            ts = session.parameters["sac.sample_time"]
            h = 0.001  # the plant's own integration step
            schedule = sac.ActionSchedule(session.nu)
            x = np.array([math.pi, 0.0])
            t, late, epoch = 0.0, 0, time.perf_counter()
            steps = int(round(args.seconds / ts))
            for k in range(steps):
                t = k * ts
                seq = session.publish(t, x)
                # Wait for this state's action, at most one sample; older
                # ones that arrive meanwhile go into the schedule too.
                while True:
                    try:
                        a = session.next_action(timeout=ts if args.real_time else 2.0)
                    except sac.Timeout:
                        late += 1
                        break
                    schedule.insert(a, t)
                    if a.seq >= seq:
                        break
                for i in range(int(round(ts / h))):
                    x = rk4(x, schedule.control(t + i * h)[0], h)
                schedule.prune_before(t)
                if args.real_time:
                    time.sleep(max(0.0, epoch + (k + 1) * ts - time.perf_counter()))
            theta = math.remainder(x[0], 2 * math.pi)
            print(f"{steps} samples of {ts} s; actions later than a sample: {late}")
            print(f"schedule insertions (applied, partly late, late, empty): {schedule.counts}")
            print(f"final theta {theta:+.4f} rad, omega {x[1]:+.4f} rad/s: "
                  f"{'balanced' if abs(theta) < 0.1 else 'NOT balanced'}")


if __name__ == "__main__":
    main()
