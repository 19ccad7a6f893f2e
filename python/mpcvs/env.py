"""`mpcvs/Servo-v0`: visual servoing as a Gymnasium environment.

A free-flying camera in a textured room must reach the view of a goal image.
Each step applies a body twist for one control period (1/240 s) through the
same Rust environment the benchmark uses: rapier rigid-body flight, actuator
limits, optional Gaussian actuation noise, collisions.

Conventions (those of the Rust crates):

- Camera frame: x right, y down, z forward (OpenCV/ViSP). Poses are
  ``world_from_camera``; the world is z up, in metres.
- Action: the body twist ``(vx, vy, vz, wx, wy, wz)`` in m/s and rad/s; a step
  applies ``T <- T exp(v dt)``. Components beyond the actuator limits are
  clamped (``info["saturated"]``).
- Photometric error ``E = mean((I - I*)^2)`` over pixels and RGB channels;
  converged when ``E`` falls below the convergence threshold (500).
- Reward ``r_t = (E_{t-1} - E_t) / 500``: the photometric error removed by the
  step, in units of the convergence threshold, so an episode's return is the
  error it removed. It is the Rust ``Env``'s reward, bit for bit.
- ``terminated``: converged or collided (``info["reason"]`` says which);
  ``truncated``: the step limit.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _core

DEFAULT_SCENE = "test-kitchen-b"

_OPTION_KEYS = ("scene", "episode")


def _check_int(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    if value < low:
        raise ValueError(f"{name} must be >= {low}, got {value}")
    return int(value)


PERTURB_FIELDS = (
    "ou_sigma",
    "ou_time_constant_s",
    "gain_std",
    "bias_std_frac",
    "latency_steps",
    "image_noise_std_grey",
    "image_contrast_gain",
    "image_brightness_offset_grey",
    "calibration_error",
)


def _perturb_json(perturb: Any) -> Optional[str]:
    """The perturbations as the JSON text the Rust side reads, or None."""
    if perturb is None:
        return None
    if not isinstance(perturb, Mapping):
        raise TypeError(f"perturb must be a dict, got {type(perturb).__name__}")
    out = {}
    for key, value in perturb.items():
        if key not in PERTURB_FIELDS:
            raise ValueError(
                f"perturb: unknown field {key!r}; expected one of {', '.join(PERTURB_FIELDS)}"
            )
        if key == "latency_steps":
            out[key] = _check_int("perturb['latency_steps']", value, 0)
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
            raise TypeError(f"perturb[{key!r}] must be a number, got {type(value).__name__}")
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"perturb[{key!r}] must be finite, got {value}")
        out[key] = value
    return json.dumps(out)


def _check_scene(scene: Any) -> str:
    if isinstance(scene, os.PathLike):
        scene = os.fspath(scene)
    if not isinstance(scene, str):
        raise TypeError(
            f"scene must be a built-in scene name or an episode .toml path, got {type(scene).__name__}"
        )
    return scene


class ServoEnv(gym.Env):
    """Servo a camera to the view of a goal image.

    Args:
        scene: a built-in scene name (``mpcvs.scenes()``) or an episode
            ``.toml`` file.
        privileged: also observe the rendered depth, the goal's depth and
            the exact optical flow to the goal (an oracle, for baselines and
            ablations), and report the camera pose in ``info``.
        width, height: image size in pixels (90 deg horizontal field of view);
            by default 512x384, or the episode file's camera.
        noise_sigma: standard deviation of the Gaussian actuation noise added
            to each twist component before integration (m/s, rad/s).
        max_steps: the step limit (truncation).
        episode: which of the scene's sampled episodes (0 is the benchmark's).
        perturb: perturbations of the loop, a dict of any of
            ``PERTURB_FIELDS`` (all off by default; seeded by ``reset``):
            ``ou_sigma`` (m/s, rad/s) and ``ou_time_constant_s`` (s, default
            0.5), correlated actuation noise; ``gain_std`` and
            ``bias_std_frac`` (of the actuator limit), actuator errors drawn
            per episode; ``latency_steps``, the command flown that many
            control periods late; ``image_noise_std_grey``,
            ``image_contrast_gain`` (default 1) and
            ``image_brightness_offset_grey``, what the camera sees against the
            goal image; ``calibration_error``, the relative error of the
            intrinsics in ``info["intrinsics"]``. Convergence is judged on the
            clean images.
        render_mode: ``None`` or ``"rgb_array"`` (current | goal |
            |difference| side by side).

    Observations (a dict of numpy arrays):
        ``rgb``, ``goal_rgb``: (H, W, 3) uint8; ``executed``: (6,) float32,
        the previous command as the actuators limited it (zeros after reset).
        With ``privileged=True`` also ``depth`` and ``goal_depth``: (H, W)
        float32 metres, 0 where no geometry; ``flow_to_goal``: (H, W, 2)
        float32 pixels, pixel p of the current image and p + F(p) of the goal
        image see the same point; ``flow_valid``: (H, W) uint8 0/1.

    Info (after reset and every step):
        ``photometric_error``, ``t_error_m``, ``r_error_deg``, ``converged``,
        ``collision``, ``reason`` (``None``, ``"converged"``,
        ``"collision"``, ``"step-limit"``), ``step``, ``dt_s``,
        ``saturated``, ``executed`` (float64, the observation's ``executed``
        at full precision) and ``intrinsics`` (``fx``, ``fy``, ``cx``,
        ``cy``, ``width``, ``height``). With ``privileged=True`` also the
        camera's and the goal's pose: ``position_m`` (3,),
        ``quaternion_wxyz`` (4,), ``goal_position_m``,
        ``goal_quaternion_wxyz`` (``world_from_camera``).

    ``reset(options={"scene": NAME, "episode": K})`` switches to another
    episode of the same image size.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 240}

    def __init__(
        self,
        scene: str = DEFAULT_SCENE,
        privileged: bool = False,
        width: Optional[int] = None,
        height: Optional[int] = None,
        noise_sigma: float = 0.0,
        max_steps: int = 1500,
        episode: int = 0,
        render_mode: Optional[str] = None,
        perturb: Optional[Mapping] = None,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} is not supported; use None or 'rgb_array'"
            )
        if not isinstance(privileged, (bool, np.bool_)):
            raise TypeError(f"privileged must be a bool, got {type(privileged).__name__}")
        if isinstance(noise_sigma, bool) or not isinstance(noise_sigma, (int, float, np.number)):
            raise TypeError(f"noise_sigma must be a number, got {type(noise_sigma).__name__}")
        self._core = _core.Env(
            _check_scene(scene),
            privileged=bool(privileged),
            width=None if width is None else _check_int("width", width, 1),
            height=None if height is None else _check_int("height", height, 1),
            noise_sigma=float(noise_sigma),
            max_steps=_check_int("max_steps", max_steps, 1),
            episode=_check_int("episode", episode, 0),
            render=render_mode is not None,
            perturb=_perturb_json(perturb),
        )
        self.render_mode = render_mode
        self.privileged = bool(privileged)
        k = self._core.intrinsics
        h, w = k["height"], k["width"]
        self.dt_s = self._core.dt_s
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.dt_s}
        low, high = (np.array(b, dtype=np.float32) for b in self._core.action_bounds)
        self.action_space = spaces.Box(low, high, shape=(6,), dtype=np.float32)
        obs = {
            "rgb": spaces.Box(0, 255, shape=(h, w, 3), dtype=np.uint8),
            "goal_rgb": spaces.Box(0, 255, shape=(h, w, 3), dtype=np.uint8),
            "executed": spaces.Box(low, high, shape=(6,), dtype=np.float32),
        }
        if self.privileged:
            far = np.finfo(np.float32).max
            # A valid flow lands inside the goal image.
            reach = float(max(w, h))
            obs["depth"] = spaces.Box(0.0, far, shape=(h, w), dtype=np.float32)
            obs["goal_depth"] = spaces.Box(0.0, far, shape=(h, w), dtype=np.float32)
            obs["flow_to_goal"] = spaces.Box(-reach, reach, shape=(h, w, 2), dtype=np.float32)
            obs["flow_valid"] = spaces.Box(0, 1, shape=(h, w), dtype=np.uint8)
        self.observation_space = spaces.Dict(obs)
        self._closed = False

    @property
    def scene(self) -> str:
        """The current scene, as given (a built-in name or a file)."""
        return self._core.scene

    @property
    def episode(self) -> int:
        """The index of the current episode among the scene's sampled ones."""
        return self._core.episode

    @property
    def intrinsics(self) -> dict:
        """The camera: ``fx``, ``fy``, ``cx``, ``cy`` (pixels), ``width``, ``height``."""
        return self._core.intrinsics

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        scene = episode = None
        if options is not None:
            if not isinstance(options, dict):
                raise TypeError(f"options must be a dict, got {type(options).__name__}")
            unknown = sorted(set(options) - set(_OPTION_KEYS))
            if unknown:
                raise ValueError(
                    f"unknown reset option(s) {unknown}; known: {list(_OPTION_KEYS)}"
                )
            if "scene" in options:
                scene = _check_scene(options["scene"])
            if "episode" in options:
                episode = _check_int("options['episode']", options["episode"], 0)
        # The actuation noise of the episode: the seed itself when given
        # (as `mpcvs run --seed`), else the next draw of the seeded generator.
        noise_seed = seed if seed is not None else int(self.np_random.integers(0, 2**63 - 1))
        return self._core.reset(noise_seed, scene=scene, episode=episode)

    def step(self, action):
        a = np.asarray(action)
        if a.dtype.kind not in "fiu":
            raise ValueError(
                f"the action must hold real numbers (vx, vy, vz, wx, wy, wz), got dtype {a.dtype}"
            )
        if a.shape != (6,):
            raise ValueError(
                f"the action must have shape (6,) (vx, vy, vz, wx, wy, wz), got {a.shape}"
            )
        a = a.astype(np.float64)
        if not np.all(np.isfinite(a)):
            bad = [i for i in range(6) if not math.isfinite(a[i])]
            raise ValueError(
                f"the action has non-finite component(s) at {bad}: {a.tolist()}; the environment is unchanged"
            )
        obs, reward, terminated, truncated, info = self._core.step(a)
        return obs, float(reward), bool(terminated), bool(truncated), info

    def render(self):
        if self.render_mode is None:
            return None
        return self._core.render()

    def close(self):
        self._closed = True

    def __repr__(self) -> str:
        return f"<ServoEnv {self._core!r}>"
