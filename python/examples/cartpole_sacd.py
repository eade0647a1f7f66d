"""The same swing-up with the controller in a sacd daemon, over Zenoh.

Start a daemon first (`sacd`, or `cargo run --release -p sac-server --bin
sacd`); it listens on tcp/127.0.0.1:7447 by default. This script simulates the
plant here and steps the remote session in lockstep: state out, action back,
integrate under the action's window, next sample. Lockstep runs ask the server
not to adapt t_calc to its latency, so the actions are the in-process ones,
bit for bit (the script checks).

    python python/examples/cartpole_sacd.py [--endpoint tcp/127.0.0.1:7447] [--seconds 30]
"""

from __future__ import annotations

import argparse
import math
import time

import sac


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--endpoint", default="tcp/127.0.0.1:7447", help="the daemon's Zenoh endpoint")
    ap.add_argument("--namespace", default="sac", help="the daemon's namespace (default sac)")
    ap.add_argument("--seconds", type=float, default=30.0, help="plant time to simulate (default 30)")
    args = ap.parse_args()

    with sac.Client(args.endpoint, namespace=args.namespace) as client:
        server = client.wait_for_server(timeout=10.0)
        print(f"server {server['server']}: {len(server['models'])} models")
        with client.create("cart-pendulum", "paper-10hz", clock="lockstep") as session:
            print(f"session {session.id} on {session.server}")
            plant = sac.Plant("cart-pendulum", "paper-10hz")
            local = sac.Controller("cart-pendulum", "paper-10hz")
            schedule = sac.ActionSchedule(session.nu)
            ts = session.parameters["sac.sample_time"]
            same = 0
            wall = time.perf_counter()
            steps = int(round(args.seconds / ts))
            for k in range(steps):
                t = k * ts
                a = session.step(t, plant.x, plant.q)
                mine = local.step(t, plant.x, plant.q)
                same += a.status == mine.status and (mine.u is None or (a.u[0] == mine.u[0] and a.tau == mine.tau))
                schedule.insert(a, t)
                plant.advance((k + 1) * ts, schedule=schedule)
                schedule.prune_before(t)
            wall = time.perf_counter() - wall
            lat = session.latency()
            theta = math.remainder(plant.x[0], 2 * math.pi)
            print(f"{steps} steps in {wall:.2f} s; round trip p50 {lat['p50']:.0f} us, p99 {lat['p99']:.0f} us")
            print(f"actions identical to the in-process controller: {same}/{steps}")
            print(f"final theta {theta:+.4f} rad, cart {plant.x[2]:+.3f} m")
            status = session.status()
            print(f"server counters: {status['counters']}")


if __name__ == "__main__":
    main()
