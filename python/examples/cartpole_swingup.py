"""The paper's cart-pendulum swing-up (its section III-A1) in this process.

SAC at 10 Hz inverts the pendulum from hanging, with the cart kept on a
[-2, 2] m track by the preset's barrier. Prints a summary and saves a plot of
the trajectory (angle, cart position, control with each action's window).

    python python/examples/cartpole_swingup.py [--out cartpole.png] [--seconds 30]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

import sac


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="plant time to simulate (default 30)")
    ap.add_argument("--out", default="cartpole.png", help="where to save the plot (default cartpole.png)")
    ap.add_argument("--no-plot", action="store_true", help="skip the plot")
    args = ap.parse_args()

    ctl = sac.Controller("cart-pendulum", "paper-10hz")
    plant = sac.Plant("cart-pendulum", "paper-10hz")
    print(f"{ctl}: x0 = {ctl.x0}, t_s = {ctl.sample_time} s, horizon {ctl.parameters['sac.horizon']} s")
    wall = time.perf_counter()
    run = sac.simulate(ctl, plant, args.seconds)
    wall = time.perf_counter() - wall

    theta = np.array([math.remainder(v, 2 * math.pi) for v in run.x[:, 0]])
    up = np.abs(theta) < 0.1
    # The first sample from which the pendulum stays within 0.1 rad of upright.
    since = next((run.t[k] for k in range(len(up)) if up[k:].all()), None)
    compute = sum(a.compute_us for a in run.actions) * 1e-6
    statuses = {}
    for a in run.actions:
        statuses[a.status] = statuses.get(a.status, 0) + 1
    print(f"{len(run.actions)} steps in {wall:.3f} s wall ({compute:.3f} s in the controller)")
    print(f"steps by status: {statuses}")
    print(f"final state: theta {theta[-1]:+.4f} rad, cart {run.x[-1, 2]:+.3f} m; "
          f"cart within [{run.x[:, 2].min():+.2f}, {run.x[:, 2].max():+.2f}] m")
    print(f"inverted (|theta| < 0.1 rad) from t = {since:.2f} s to the end" if since is not None else "not inverted")

    if args.no_plot:
        return
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: pip install './python[examples]' for the plot")
        return
    fig, ax = plt.subplots(3, 1, sharex=True, figsize=(9, 7))
    ax[0].plot(run.t, theta)
    ax[0].set_ylabel("theta [rad]")
    ax[0].axhline(0, color="grey", lw=0.5)
    ax[1].plot(run.t, run.x[:, 2])
    ax[1].set_ylabel("cart x [m]")
    for a in run.actions:
        if a.u is not None:
            ax[2].hlines(a.u[0], a.start, a.end, color="C1")
    ax[2].set_ylabel("u [m/s^2] (action windows)")
    ax[2].set_xlabel("t [s]")
    fig.suptitle("SAC cart-pendulum swing-up, 10 Hz (in process)")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"plot: {args.out}")


if __name__ == "__main__":
    main()
