"""mpcvs: deep model-predictive visual servoing.

- ``gymnasium.make("mpcvs/Servo-v0", scene=..., privileged=...)``: the
  environment (see :class:`mpcvs.ServoEnv`).
- ``mpcvs.Agent(name, flow="exact", depth="exact", config=None)``: the Rust
  agents (MPC-LSTM, DFVS, ...) as baselines; ``mpcvs.agents()`` lists them.
- ``mpcvs.benchmark(make_policy, name=..., out=...)`` and
  ``mpcvs.report(out)``: score a Python controller beside the Rust ones.
"""

import gymnasium as _gym

from . import _core
from ._core import __version__, agent_summaries, agents, scenes
from .benchmark import benchmark, report
from .env import ServoEnv

Agent = _core.Agent
"""A registered Rust agent: ``Agent(name, flow="exact", depth="exact", config=None)``.

``reset(seed=0)``; ``act(obs, info)`` returns the twist as a (6,) float64
array for the dicts ``mpcvs/Servo-v0`` returned. ``config`` overrides the
agent's settings key by key; ``flow`` (``exact``, ``dis``) and ``depth``
(``exact``, ``flow-depth``, ``heuristic``, ``constant``) choose its
perception. An agent that reads privileged observations (``exact`` flow or
depth) raises ``ValueError`` on an environment made without
``privileged=True``.
"""

ENV_ID = "mpcvs/Servo-v0"

if ENV_ID not in _gym.registry:
    _gym.register(id=ENV_ID, entry_point="mpcvs.env:ServoEnv")

__all__ = [
    "Agent",
    "ENV_ID",
    "ServoEnv",
    "__version__",
    "agent_summaries",
    "agents",
    "benchmark",
    "report",
    "scenes",
]
