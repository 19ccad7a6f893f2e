"""Shared helpers of the Python tests: small, fast environments."""

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import mpcvs

HERE = os.path.dirname(os.path.abspath(__file__))
EXAMPLES = os.path.join(os.path.dirname(HERE), "examples")
SCENE = "test-kitchen-b"


def make_small(**kwargs):
    """A 128x96 environment: fast enough for tests that only need semantics."""
    args = dict(scene=SCENE, width=128, height=96)
    args.update(kwargs)
    return gym.make(mpcvs.ENV_ID, **args)


def run_python(code, env=None, timeout=600):
    """Run `code` in a fresh interpreter; return its stdout."""
    full_env = dict(os.environ)
    full_env.update(env or {})
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=full_env,
        timeout=timeout,
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def rollout(env, seed, steps, actions_seed=0):
    """Observations, rewards and infos of `steps` seeded random steps."""
    rng = np.random.default_rng(actions_seed)
    obs, info = env.reset(seed=seed)
    trace = [(obs, 0.0, info)]
    for _ in range(steps):
        a = rng.uniform(-0.3, 0.3, size=6).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(a)
        trace.append((obs, reward, info))
        if terminated or truncated:
            break
    return trace


@pytest.fixture
def small_env():
    env = make_small()
    yield env
    env.close()
