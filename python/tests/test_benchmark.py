"""A Python controller scored beside a Rust agent in one table."""

import csv
import os
import subprocess
import sys

import numpy as np
import pytest

import mpcvs
from conftest import EXAMPLES

sys.path.insert(0, EXAMPLES)
from dfvs_numpy import NumpyDfvs  # noqa: E402

SCENES = ["test-kitchen-b", "test-office-b"]


def test_numpy_dfvs_beside_rust_dfvs(tmp_path):
    out = str(tmp_path)
    summaries = mpcvs.benchmark(NumpyDfvs, name="numpy-dfvs", out=out, scenes=SCENES, progress=False)
    assert [s["scene"] for s in summaries] == SCENES
    assert all(s["converged"] for s in summaries), [s["reason"] for s in summaries]
    for scene in SCENES:
        for f in ["steps.csv", "summary.json", "final.png"]:
            assert os.path.exists(os.path.join(out, "runs", "numpy-dfvs", scene, f)), f
    code = mpcvs._core.cli(
        ["mpcvs", "reproduce", "--out", out, "--agents", "dfvs", "--scenes", ",".join(SCENES),
         "--no-progress"]
    )
    assert code == 0
    # The console script, as a user would type it.
    done = subprocess.run(
        [sys.executable, "-m", "mpcvs.cli", "report", "--out", out],
        capture_output=True, text=True,
    )
    assert done.returncode == 0, done.stderr
    assert "numpy-dfvs" in done.stdout
    table = open(os.path.join(out, "table.md")).read()
    rows = {line.split("|")[1].strip(): line for line in table.splitlines() if line.startswith("| ")}
    assert "numpy-dfvs" in rows and "dfvs" in rows
    assert "| 2/2 |" in rows["numpy-dfvs"] and "| 2/2 |" in rows["dfvs"]
    with open(os.path.join(out, "table.csv")) as f:
        approaches = {r["approach"]: r for r in csv.DictReader(f)}
    assert approaches["numpy-dfvs"]["flow"] == "exact"
    for png in ["photometric_error.png", "trajectories.png", "final_error_grid.png"]:
        assert os.path.getsize(os.path.join(out, png)) > 0
    assert mpcvs.report(out)["approaches"] == ["dfvs", "numpy-dfvs"]


class Broken:
    def reset(self, seed):
        self.steps = 0

    def act(self, obs, info):
        self.steps += 1
        if self.steps == 3:
            raise KeyError("the policy's own bug")
        return np.zeros(6)


class WrongShape:
    def reset(self, seed):
        pass

    def act(self, obs, info):
        return np.zeros(5)


def test_policy_errors_stop_the_run_and_reach_the_caller(tmp_path):
    kwargs = dict(out=str(tmp_path), scenes=SCENES[:1], width=64, height=48, progress=False)
    with pytest.raises(KeyError, match="the policy's own bug"):
        mpcvs.benchmark(Broken, name="broken", **kwargs)
    assert not os.path.exists(tmp_path / "runs" / "broken" / SCENES[0] / "summary.json")
    with pytest.raises(ValueError, match="5 numbers, not 6"):
        mpcvs.benchmark(WrongShape, name="wrong", **kwargs)
    with pytest.raises(ValueError, match="one directory name"):
        mpcvs.benchmark(WrongShape, name="a/b", **kwargs)
    with pytest.raises(ValueError, match="no-such-room"):
        mpcvs.benchmark(WrongShape, name="x", **dict(kwargs, scenes=["no-such-room"]))
    with pytest.raises(ValueError, match="flow"):
        mpcvs.benchmark(WrongShape, name="x", flow="magic", **kwargs)
    with pytest.raises(ValueError, match="callable"):
        mpcvs.benchmark(WrongShape(), name="x", **kwargs)


def test_image_only_perception_for_a_python_policy(tmp_path):
    seen = {}

    class Look:
        def reset(self, seed):
            pass

        def act(self, obs, info):
            seen.update(obs)
            return np.zeros(6)

    mpcvs.benchmark(Look, name="look", out=str(tmp_path), scenes=SCENES[:1], flow="dis",
                    depth="flow-depth", width=128, height=96, max_steps=2, progress=False)
    assert "goal_depth" not in seen and seen["flow_to_goal"].shape == (96, 128, 2)
    assert seen["flow_valid"].any()
