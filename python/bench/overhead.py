"""What a Python call adds to a SAC step, and how steps scale over threads.

For cp-1khz (the reduced cart-pendulum at 1 kHz, the paper's case III-A2):

1. runs the closed loop once to record its 10 000 states;
2. replays them through a fresh controller, timing each `Controller.step`
   call from Python (perf_counter_ns around the call) against the Rust step
   inside it (the Action's compute_us, timed in Rust around the step alone):
   the difference is what the binding adds (argument reading, GIL release,
   the Action object);
3. as a baseline from outside Python, in the same run: `paper-cases --case
   cp-1khz`'s own per-step compute;
4. steps the same replay from 1, 2 (and more, up to the cores) threads at
   once, one controller each, and prints the total rate; the same for the
   SLIP on stairs, a step about ten times heavier.

Run from the repository root after `pip install ./python` and a release
build: python3 python/bench/overhead.py [--rounds 5]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import threading
import time
from pathlib import Path
from statistics import median

import sac

REPO = Path(__file__).resolve().parents[2]
MODEL, PRESET = "cart-pendulum-reduced", "paper-1khz"


def record_states(model=MODEL, preset=PRESET, seconds=10.0):
    ctl = sac.Controller(model, preset)
    plant = sac.Plant(model, preset)
    run = sac.simulate(ctl, plant, seconds)
    ts = ctl.sample_time
    return [(k * ts, run.x[k].copy(), 0) for k in range(len(run.actions))]


def replay(states):
    ctl = sac.Controller(MODEL, PRESET)
    step = ctl.step
    wall = 0
    rust = 0.0
    for t, x, _ in states:
        t0 = time.perf_counter_ns()
        a = step(t, x)
        wall += time.perf_counter_ns() - t0
        rust += a.compute_us
    n = len(states)
    return wall / n / 1e3, rust / n


def threaded(model, preset, states, k: int) -> float:
    barrier = threading.Barrier(k + 1)

    def work():
        ctl = sac.Controller(model, preset)
        barrier.wait()
        for t, x, _ in states:
            ctl.step(t, x)

    threads = [threading.Thread(target=work) for _ in range(k)]
    for th in threads:
        th.start()
    barrier.wait()
    t0 = time.perf_counter()
    for th in threads:
        th.join()
    return k * len(states) / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5, help="replays per figure; the median is printed")
    ap.add_argument("--bin-dir", default=os.environ.get("SAC_BIN_DIR", str(REPO / "target" / "release")))
    args = ap.parse_args()

    states = record_states()
    print(f"cp-1khz: {len(states)} states; {args.rounds} rounds each; load average {os.getloadavg()}")
    rounds = [replay(states) for _ in range(args.rounds)]
    py = median(r[0] for r in rounds)
    rust = median(r[1] for r in rounds)
    out = subprocess.run(
        [str(Path(args.bin_dir) / "paper-cases"), "--case", "cp-1khz", "--json", "--no-plots", "--no-csv"],
        check=True, capture_output=True, text=True,
    ).stdout
    (row,) = json.loads(out)
    baseline = row["compute_s"] / row["steps"] * 1e6
    print()
    print(f"{'per step (mean, us)':<44}{'value':>10}")
    print(f"{'Python call, Controller.step':<44}{py:>10.2f}")
    print(f"{'Rust step inside that call':<44}{rust:>10.2f}")
    print(f"{'added by the binding':<44}{py - rust:>10.2f}")
    print(f"{'baseline: paper-cases (Rust only) step':<44}{baseline:>10.2f}")
    print(f"{'Python call minus the baseline':<44}{py - baseline:>10.2f}")
    print()
    cores = os.cpu_count() or 1
    # A light step (cp-1khz) and a heavy one (the hybrid SLIP on stairs): the
    # GIL is held between steps, so the lighter the step, the more the
    # threads queue for it.
    print(f"{'model':<34}{'threads':>8}{'steps/s':>12}{'speed-up':>10}{'us/step':>10}")
    for model, preset, seconds, st in [(MODEL, PRESET, 10.0, states), ("slip", "stairs", 3.0, None)]:
        st = st or record_states(model, preset, seconds)
        single = median(threaded(model, preset, st, 1) for _ in range(args.rounds))
        for k in range(1, max(2, cores) + 1):
            rate = single if k == 1 else median(threaded(model, preset, st, k) for _ in range(args.rounds))
            print(f"{model + '/' + preset:<34}{k:>8}{rate:>12.0f}{rate / single:>10.2f}{1e6 / single:>10.1f}")


if __name__ == "__main__":
    main()
