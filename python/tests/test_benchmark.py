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


def gif_frame_count(path):
    """Frames of a GIF, counted by walking its blocks (no image library)."""
    data = open(path, "rb").read()
    assert data[:6] == b"GIF89a", data[:6]
    pos = 13
    flags = data[10]
    if flags & 0x80:
        pos += 3 * (2 << (flags & 7))

    def skip_sub_blocks(p):
        while data[p]:
            p += data[p] + 1
        return p + 1

    frames = 0
    while data[pos] != 0x3B:
        if data[pos] == 0x21:  # extension: label, then sub-blocks
            pos = skip_sub_blocks(pos + 2)
        elif data[pos] == 0x2C:  # image: descriptor, local table, LZW data
            frames += 1
            local = data[pos + 9]
            pos += 10
            if local & 0x80:
                pos += 3 * (2 << (local & 7))
            pos = skip_sub_blocks(pos + 1)
        else:
            raise AssertionError(f"unexpected GIF block {data[pos]:#x} at {pos}")
    return frames


def test_benchmark_writes_episode_videos_that_change_nothing(tmp_path):
    kwargs = dict(out=str(tmp_path), scenes=SCENES[:1], flow="dis", depth="flow-depth",
                  width=128, height=96, max_steps=25, progress=False)
    plain = mpcvs.benchmark(NumpyDfvs, name="plain", **kwargs)
    filmed = mpcvs.benchmark(NumpyDfvs, name="filmed", video=True, video_every=7, **kwargs)
    episode = lambda name: tmp_path / "runs" / name / SCENES[0]  # noqa: E731
    assert not (episode("plain") / "episode.gif").exists()
    gif = episode("filmed") / "episode.gif"
    iterations = filmed[0]["iterations"]
    # A frame at every multiple of 7 before the last step, and the last view.
    assert gif_frame_count(gif) == -(-iterations // 7) + 1
    timing = {"render_ms", "flow_ms", "depth_ms", "controller_ms", "cpu_ms", "act_wall_ms", "total_ms"}

    def steps(name):
        with open(episode(name) / "steps.csv") as f:
            return [{k: v for k, v in r.items() if k not in timing} for r in csv.DictReader(f)]

    assert steps("plain") == steps("filmed")
    assert plain[0]["iterations"] == iterations
    with pytest.raises(ValueError, match="video_every"):
        mpcvs.benchmark(NumpyDfvs, name="x", video=True, video_every=0, **kwargs)
    with pytest.raises(TypeError, match="video_every"):
        mpcvs.benchmark(NumpyDfvs, name="x", video=True, video_every=2.5, **kwargs)
