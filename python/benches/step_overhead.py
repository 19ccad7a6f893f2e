"""What a step costs from Python beyond the same step in Rust.

Alternates blocks of `env.step` from Python (through gymnasium.make's
wrappers) with blocks of the same Rust `Env::step` timed inside Rust, in one
process and one environment, so that the host's speed drift hits both alike.
Prints the medians per step and their difference, privileged off and on.

    python python/benches/step_overhead.py [--size 512x384] [--blocks 20] [--steps 25]
"""

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np

import mpcvs


def measure(privileged, width, height, blocks, steps):
    env = gym.make(mpcvs.ENV_ID, scene="test-kitchen-b", privileged=privileged,
                   width=width, height=height, max_steps=100000)
    core = env.unwrapped._core
    zero32, zero64 = np.zeros(6, np.float32), np.zeros(6, np.float64)
    env.reset(seed=0)
    py_times, rust_times = [], []
    for _ in range(blocks):
        for _ in range(steps):
            t0 = time.perf_counter()
            env.step(zero32)
            py_times.append(time.perf_counter() - t0)
        rust_times.extend(core._bench_rust_steps(zero64, steps))
    env.close()
    return statistics.median(py_times) * 1e3, statistics.median(rust_times) * 1e3


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", default="512x384")
    p.add_argument("--blocks", type=int, default=20)
    p.add_argument("--steps", type=int, default=25)
    a = p.parse_args()
    w, h = (int(v) for v in a.size.split("x"))
    print(f"{w}x{h}, {a.blocks} blocks of {a.steps} steps each way; medians per step")
    print("| privileged | Python step (ms) | Rust step (ms) | Python - Rust (ms) |")
    print("| --- | --- | --- | --- |")
    for privileged in (False, True):
        py_ms, rust_ms = measure(privileged, w, h, a.blocks, a.steps)
        print(f"| {privileged} | {py_ms:.3f} | {rust_ms:.3f} | {py_ms - rust_ms:.3f} |")


if __name__ == "__main__":
    main()
