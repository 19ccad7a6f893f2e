"""The Rust agents driven from Python, against the `mpcvs run` command."""

import json
import os

import gymnasium as gym
import numpy as np
import pytest

import mpcvs
from conftest import SCENE


def test_registry_is_listed():
    names = mpcvs.agents()
    assert {"mpc-lstm", "mpc-mlp", "cem-mpc", "dfvs", "photovs", "pose-regression"} <= set(names)
    assert dict(mpcvs.agent_summaries()).keys() == set(names)


def drive(name, scene=SCENE):
    env = gym.make(mpcvs.ENV_ID, scene=scene, privileged=True)
    agent = mpcvs.Agent(name)
    obs, info = env.reset(seed=0)
    agent.reset(seed=0)
    done = False
    while not done:
        action = agent.act(obs, info)
        assert action.dtype == np.float64 and action.shape == (6,)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    return info


@pytest.mark.parametrize("name", ["dfvs", "mpc-lstm"])
def test_rust_agents_from_python_match_mpcvs_run(name, tmp_path):
    info = drive(name)
    out = tmp_path / name
    code = mpcvs._core.cli(
        ["mpcvs", "run", "--agent", name, "--scene", SCENE, "--flow", "exact",
         "--depth", "exact", "--seed", "0", "--out", str(out)]
    )
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert info["converged"] and summary["converged"]
    assert info["step"] == summary["iterations"]
    # Bit for bit: the same trajectory, so the same final error.
    assert info["t_error_m"] == summary["t_error_m"]
    assert info["r_error_deg"] == summary["r_error_deg"]


def test_agent_config_is_reported_and_applied():
    agent = mpcvs.Agent("dfvs", config={"lambda_per_s": 3.0})
    assert agent.config["lambda_per_s"] == 3.0
    assert agent.config["perception"]["flow"] == "exact"
    assert agent.privileged_inputs == {"depth": True, "flow_to_goal": True, "pose": False}
    image_only = mpcvs.Agent("dfvs", flow="dis", depth="flow-depth")
    assert not any(image_only.privileged_inputs.values())
    # The agent's own config wins over the flow argument.
    mixed = mpcvs.Agent("dfvs", config={"perception": {"flow": "dis"}})
    assert mixed.config["perception"]["flow"] == "dis"


def test_image_only_agent_runs_on_an_unprivileged_env():
    env = gym.make(mpcvs.ENV_ID, scene=SCENE, width=128, height=96)
    agent = mpcvs.Agent("dfvs", flow="dis", depth="flow-depth")
    obs, info = env.reset(seed=0)
    agent.reset(0)
    for _ in range(3):
        a = agent.act(obs, info)
        assert np.all(np.isfinite(a))
        obs, _, _, _, info = env.step(a)
