"""Two environments stepping in parallel processes (gymnasium AsyncVectorEnv).

Each worker process builds its own environment; the Rust side makes its
thread pool again in every process, so forked workers are safe.

    python vector_envs.py
"""

import gymnasium as gym
import numpy as np

import mpcvs  # noqa: F401  (registers mpcvs/Servo-v0)


def make(scene):
    return lambda: gym.make("mpcvs/Servo-v0", scene=scene, width=128, height=96)


def main(steps=20):
    envs = gym.vector.AsyncVectorEnv([make("test-kitchen-b"), make("test-office-a")])
    obs, info = envs.reset(seed=[0, 1])
    print("batched rgb:", obs["rgb"].shape, "photometric errors:", info["photometric_error"])
    envs.action_space.seed(0)
    for _ in range(steps):
        obs, reward, terminated, truncated, info = envs.step(0.1 * envs.action_space.sample())
    print("after", steps, "steps: rewards", np.round(reward, 4), "errors", info["photometric_error"])
    obs, info = envs.reset(seed=[2, 3])
    print("reset again: steps", info["step"])
    envs.close()
    return obs, info


if __name__ == "__main__":
    main()
