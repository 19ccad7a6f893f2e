"""Score a Python controller on the benchmark, beside the Rust agents."""

from __future__ import annotations

import os
from typing import Any, Callable, Optional, Sequence, Union

from . import _core
from .env import _perturb_json

PathLike = Union[str, "os.PathLike[str]"]


def benchmark(
    make_policy: Callable[[], Any],
    name: str = "my-agent",
    out: PathLike = "results",
    scenes: Optional[Sequence[str]] = None,
    flow: str = "exact",
    depth: str = "exact",
    *,
    width: Optional[int] = None,
    height: Optional[int] = None,
    noise_sigma: float = 0.0,
    max_steps: int = 1500,
    seed: int = 0,
    resume: bool = False,
    progress: bool = True,
    perturb: Optional[dict] = None,
    video: bool = False,
    video_every: int = 20,
) -> list:
    """Run a policy on the benchmark episodes through the benchmark's runner.

    ``make_policy()`` is called once per episode and must return an object
    with ``reset(seed)`` and ``act(obs, info)``; ``act`` gets the observation
    and info dicts of ``mpcvs/Servo-v0`` with ``privileged=True`` and returns
    the body twist ``(vx, vy, vz, wx, wy, wz)``. With ``flow="dis"`` or an
    estimated ``depth`` (``"flow-depth"``, ``"heuristic"``, ``"constant"``)
    the observation's ``flow_to_goal``, ``flow_valid`` and ``depth`` hold
    what the Rust agents' perception estimates from the images (then there
    is no ``goal_depth``).

    Each episode is written to ``out/runs/<name>/<scene>/`` (``steps.csv``,
    ``summary.json``, ``final.png``), exactly as ``mpcvs reproduce`` writes
    the Rust agents'; ``mpcvs.report(out)`` (or ``mpcvs report --out``) then
    puts every approach under ``out`` in one table. ``scenes`` defaults to
    the 10 test scenes. Without ``resume`` every episode of ``name`` runs
    again; with it, finished ones are kept. An exception in the policy stops
    the run and is raised here; so is Ctrl-C.

    ``perturb`` perturbs every episode as ``mpcvs.ServoEnv``'s argument of
    that name does (the episode's seed draws the perturbations).

    ``video=True`` also writes ``episode.gif`` beside each episode's
    ``steps.csv``, as ``mpcvs reproduce --videos`` does: the current view,
    the goal, their absolute difference and the flow to the goal the policy
    was given, a frame every ``video_every`` steps and the last, with the
    step, the photometric error and the pose error on each. The frames are
    taken outside the timed part of a step, and the episode is the same
    with or without them.

    Returns the summaries of the episodes (the ``summary.json`` dicts).
    """
    if not isinstance(name, str):
        raise TypeError(f"name must be a str, got {type(name).__name__}")
    if not isinstance(video_every, int) or isinstance(video_every, bool):
        raise TypeError(f"video_every must be an int, got {type(video_every).__name__}")
    if video_every < 1:
        raise ValueError(f"video_every must be at least 1, got {video_every}")
    if scenes is not None:
        if isinstance(scenes, (str, os.PathLike)):
            scenes = [scenes]
        scenes = [os.fspath(s) for s in scenes]
    return _core.benchmark(
        make_policy,
        name,
        os.fspath(out),
        scenes=scenes,
        flow=flow,
        depth=depth,
        width=width,
        height=height,
        noise_sigma=float(noise_sigma),
        max_steps=int(max_steps),
        seed=int(seed),
        resume=bool(resume),
        progress=bool(progress),
        perturb=_perturb_json(perturb),
        video_every_steps=video_every if video else None,
    )


def report(out: PathLike = "results") -> dict:
    """Rebuild ``table.md``, ``table.csv`` and the figures of ``out`` from
    every finished episode under ``out/runs/``, whichever command or
    language ran it. Returns what the table covers: ``approaches``,
    ``scenes``, ``episodes`` and the tables' paths."""
    return _core.report(os.fspath(out))
