"""A rollout with random actions: the environment's contract in 30 lines.

    python random_agent.py [STEPS]
"""

import sys

import gymnasium as gym
import numpy as np

import mpcvs  # noqa: F401  (registers mpcvs/Servo-v0)


def main(steps=100):
    env = gym.make("mpcvs/Servo-v0", scene="test-kitchen-b", width=128, height=96)
    obs, info = env.reset(seed=0)
    env.action_space.seed(0)
    print("observation:", {k: (v.shape, v.dtype.name) for k, v in obs.items()})
    print(f"start: E = {info['photometric_error']:.0f}, {info['t_error_m']:.3f} m from the goal")
    total = 0.0
    for t in range(steps):
        # Small random twists: a tenth of the actuator limits.
        obs, reward, terminated, truncated, info = env.step(0.1 * env.action_space.sample())
        total += reward
        if terminated or truncated:
            print(f"ended at step {t + 1}: {info['reason']}")
            obs, info = env.reset()
    print(f"after {steps} steps: E = {info['photometric_error']:.0f}, return {total:.3f}")
    env.close()
    return total


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 100)
