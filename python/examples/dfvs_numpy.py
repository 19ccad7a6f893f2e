"""DFVS (flow-based IBVS) in numpy, servoing on the privileged flow and depth.

Each pixel's flow to the goal F and inverse depth rho give two rows of the
interaction matrix L (Chaumette and Hutchinson, "Visual servo control, Part
I", IEEE RAM 2006, eq. 11, in pixels); the twist is the damped least-squares
solution v = gain (H + mu diag(H))^-1 L^T F with H = L^T L.

    python dfvs_numpy.py [SCENE]
"""

import sys

import gymnasium as gym
import numpy as np

import mpcvs  # noqa: F401  (registers mpcvs/Servo-v0)


def dfvs_twist(obs, info, gain=30.0, mu=0.05, stride=2):
    k = info["intrinsics"]
    rows, cols = np.mgrid[0 : k["height"] : stride, 0 : k["width"] : stride]
    depth = obs["depth"][::stride, ::stride].ravel()
    flow = obs["flow_to_goal"][::stride, ::stride].reshape(-1, 2).astype(np.float64)
    ok = (obs["flow_valid"][::stride, ::stride].ravel() > 0) & (depth > 0)
    x = (cols.ravel()[ok] + 0.5 - k["cx"]) / k["fx"]
    y = (rows.ravel()[ok] + 0.5 - k["cy"]) / k["fy"]
    rho = 1.0 / depth[ok].astype(np.float64)
    zero = np.zeros_like(x)
    lx = k["fx"] * np.stack([-rho, zero, x * rho, x * y, -(1 + x * x), y], axis=1)
    ly = k["fy"] * np.stack([zero, -rho, y * rho, 1 + y * y, -x * y, -x], axis=1)
    L = np.concatenate([lx, ly])
    F = np.concatenate([flow[ok, 0], flow[ok, 1]])
    H = L.T @ L
    return gain * np.linalg.solve(H + mu * np.diag(np.diag(H)), L.T @ F)


class NumpyDfvs:
    """A policy for mpcvs.benchmark: reset(seed) and act(obs, info)."""

    def reset(self, seed):
        pass

    def act(self, obs, info):
        return dfvs_twist(obs, info)


def main(scene="test-kitchen-b"):
    env = gym.make("mpcvs/Servo-v0", scene=scene, privileged=True)
    obs, info = env.reset(seed=0)
    print(f"{scene}: start {info['t_error_m']:.3f} m, {info['r_error_deg']:.2f} deg")
    terminated = truncated = False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(dfvs_twist(obs, info))
    print(
        f"{info['reason']} after {info['step']} steps: {info['t_error_m']:.4f} m, "
        f"{info['r_error_deg']:.3f} deg, photometric error {info['photometric_error']:.1f}"
    )
    return info


if __name__ == "__main__":
    info = main(*sys.argv[1:2])
    sys.exit(0 if info["converged"] else 1)
