"""Agent steps per second from Python against the Rust simulator's own rate, in one run.

    python sim-py/bench.py [--map studio-2n2h] [--envs 64] [--seconds 5] [--actor PATH]

Runs `actor bench` (one thread, Rust alone) and then the Python pool with 1 and 2 threads,
with and without copying the observations, and prints a table: steps/s and the share of the
Rust rate per thread (the goal is at least 70 %). Actions are drawn in blocks beforehand, so
the figure is the pool's cost, not numpy's random generator's.
"""

import argparse
import json
import subprocess
import time
from pathlib import Path

import numpy as np

import lsa_sim

REPO = Path(__file__).resolve().parents[1]


def python_rate(map_name, envs, threads, copy, seconds):
    env = lsa_sim.make(map_name, num_envs=envs, seed=1, num_threads=threads, copy=copy)
    env.reset()
    actions = np.random.default_rng(1).integers(0, 3, size=(256, envs))
    for k in range(20):
        env.step(actions[k])
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for row in actions:
            env.step(row)
        steps += len(actions) * envs
    return steps / (time.perf_counter() - start)


def rust_rate(actor, map_name, seconds):
    out = subprocess.run(
        [str(actor), "bench", "--map", map_name, "--seconds", str(seconds), "--json"],
        check=True, capture_output=True, text=True,
    ).stdout
    return json.loads(out)["steps_per_sec"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="studio-2n2h")
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--actor", default=str(REPO / "target" / "release" / "actor"))
    args = parser.parse_args()

    rust = rust_rate(args.actor, args.map, args.seconds)
    rows = [("Rust, actor bench", 1, rust)]
    for threads in (1, 2):
        for copy in (True, False):
            rate = python_rate(args.map, args.envs, threads, copy, args.seconds)
            rows.append((f"Python, {args.envs} envs, copy={copy}", threads, rate))
    print(f"map {args.map}, {args.seconds:g} s per row")
    print(f"| {'what':<34} | threads | agent steps/s | per thread vs Rust |")
    print(f"|{'-' * 36}|---------|---------------|--------------------|")
    for what, threads, rate in rows:
        share = rate / threads / rust
        print(f"| {what:<34} | {threads:>7} | {rate:>13,.0f} | {share:>17.0%} |")


if __name__ == "__main__":
    main()
