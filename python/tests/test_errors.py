"""Bad input: a ValueError that names the problem, and nothing changed."""

import gymnasium as gym
import numpy as np
import pytest

import mpcvs
from conftest import SCENE, make_small


def first_step(env):
    obs, *_rest, info = env.step(np.full(6, 0.2, np.float32))
    return obs["rgb"], info["step"], info["photometric_error"]


@pytest.mark.parametrize(
    "action, needle",
    [
        (np.zeros(5), "shape"),
        (np.zeros((6, 1)), "shape"),
        (np.zeros((2, 6)), "shape"),
        (0.0, "shape"),
        (["a"] * 6, "dtype"),
        (np.array([None] * 6), "dtype"),
        (np.zeros(6, dtype=bool), "dtype"),
        (np.zeros(6, dtype=complex), "dtype"),
        (np.array([0, np.nan, 0, 0, 0, 0]), "non-finite"),
        (np.array([0, 0, 0, np.inf, 0, 0], np.float32), "non-finite"),
        (np.array([-np.inf, 0, 0, 0, 0, 0]), "non-finite"),
    ],
)
def test_bad_actions_are_refused_and_change_nothing(action, needle):
    env = make_small()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=needle):
        env.step(action)
    fresh = make_small()
    fresh.reset(seed=0)
    rgb, step, error = first_step(env)
    rgb0, step0, error0 = first_step(fresh)
    assert step == step0 == 1
    assert error == error0
    np.testing.assert_array_equal(rgb, rgb0)


def test_actions_of_any_real_dtype_are_taken():
    env = make_small()
    env.reset(seed=0)
    for a in [np.zeros(6, np.float64), np.zeros(6, np.int32), [0.0] * 6, (0, 0, 0, 0, 0, 0)]:
        env.step(a)


def test_unknown_scene():
    with pytest.raises(ValueError, match="no-such-room"):
        make_small(scene="no-such-room")


def test_unknown_scene_on_reset_keeps_the_episode(small_env):
    small_env.reset(seed=0)
    before = first_step(small_env)
    with pytest.raises(ValueError, match="no-such-room"):
        small_env.reset(seed=0, options={"scene": "no-such-room"})
    assert small_env.unwrapped.scene == SCENE
    small_env.reset(seed=0)
    after = first_step(small_env)
    assert before[2] == after[2]


def test_unknown_reset_option(small_env):
    with pytest.raises(ValueError, match="unknown reset option"):
        small_env.reset(options={"sceen": SCENE})


def test_unreadable_episode_files(tmp_path):
    missing = tmp_path / "missing.toml"
    with pytest.raises(ValueError, match="missing.toml"):
        make_small(scene=str(missing))
    garbage = tmp_path / "garbage.toml"
    garbage.write_text("this is [not toml")
    with pytest.raises(ValueError, match="garbage.toml"):
        make_small(scene=str(garbage))
    incomplete = tmp_path / "incomplete.toml"
    incomplete.write_text('scene = "test-office-a"\n[initial]\nposition_m = [1.0, 2.0, 1.5]\n')
    with pytest.raises(ValueError):
        make_small(scene=str(incomplete))
    no_mesh = tmp_path / "no_mesh.toml"
    no_mesh.write_text(
        'scene_file = "absent.glb"\n'
        "[initial]\nposition_m = [1.0, 2.0, 1.5]\nlook_at_m = [3.0, 2.0, 1.2]\n"
        "[goal]\nposition_m = [1.2, 2.3, 1.5]\nlook_at_m = [3.0, 2.5, 1.2]\n"
    )
    with pytest.raises(ValueError, match="absent.glb"):
        make_small(scene=str(no_mesh))


def test_an_episode_file_runs_with_its_own_camera(tmp_path):
    ep = tmp_path / "mine.toml"
    ep.write_text(
        'scene = "test-office-a"\n'
        "[initial]\nposition_m = [1.0, 2.0, 1.5]\nlook_at_m = [3.0, 2.0, 1.2]\n"
        "[goal]\nposition_m = [1.2, 2.3, 1.5]\nlook_at_m = [3.0, 2.5, 1.2]\n"
        "[intrinsics]\nwidth = 80\nheight = 60\nhfov_deg = 90.0\n"
    )
    env = gym.make(mpcvs.ENV_ID, scene=ep)
    obs, info = env.reset(seed=0)
    assert obs["rgb"].shape == (60, 80, 3) and env.unwrapped.scene == str(ep)
    with pytest.raises(ValueError, match="80x60"):
        gym.make(mpcvs.ENV_ID, scene=str(ep), width=128, height=96)
    with pytest.raises(ValueError, match="one episode"):
        env.reset(options={"episode": 1})


@pytest.mark.parametrize(
    "kwargs, error, needle",
    [
        (dict(width=0), ValueError, "width"),
        (dict(noise_sigma=-1.0), ValueError, "noise_sigma"),
        (dict(noise_sigma=float("nan")), ValueError, "noise_sigma"),
        (dict(max_steps=0), ValueError, "max_steps"),
        (dict(episode=-1), ValueError, "episode"),
        (dict(privileged="yes"), TypeError, "privileged"),
        (dict(width="wide"), TypeError, "width"),
        (dict(scene=3), TypeError, "scene"),
    ],
)
def test_bad_settings(kwargs, error, needle):
    with pytest.raises(error, match=needle):
        make_small(**kwargs)


def test_unsupported_render_mode():
    with pytest.raises(ValueError, match="render_mode"):
        mpcvs.ServoEnv(render_mode="human")


def test_step_after_the_end_raises():
    env = make_small(max_steps=1).unwrapped
    env.reset(seed=0)
    env.step(np.zeros(6, np.float32))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(6, np.float32))
    env.reset(seed=0)
    env.step(np.zeros(6, np.float32))


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        make_small().unwrapped.step(np.zeros(6, np.float32))


def test_unknown_agent_and_config_keys():
    with pytest.raises(ValueError, match="unknown agent `dvfs`"):
        mpcvs.Agent("dvfs")
    with pytest.raises(ValueError, match="lambda_per_sec"):
        mpcvs.Agent("dfvs", config={"lambda_per_sec": 3.0})
    with pytest.raises(ValueError, match="dfvs.lambda_per_s.*expected f64"):
        mpcvs.Agent("dfvs", config={"lambda_per_s": "fast"})
    with pytest.raises(ValueError, match="dfvs.perception.depth.kind"):
        mpcvs.Agent("dfvs", config={"perception": {"depth": {"kind": "guess"}}})
    with pytest.raises(ValueError, match="must be finite"):
        mpcvs.Agent("dfvs", config={"lambda_per_s": -1.0})
    with pytest.raises(ValueError, match="flow"):
        mpcvs.Agent("dfvs", flow="magic")
    with pytest.raises(ValueError, match="not a setting"):
        mpcvs.Agent("dfvs", config={"lambda_per_s": object()})


def test_agent_without_its_privileged_inputs_says_what_to_enable():
    env = make_small()
    obs, info = env.reset(seed=0)
    for name in ["dfvs", "mpc-lstm", "photovs"]:
        with pytest.raises(ValueError, match="privileged=True"):
            mpcvs.Agent(name).act(obs, info)


def test_agent_inputs_of_the_wrong_kind():
    env = make_small(privileged=True)
    obs, info = env.reset(seed=0)
    agent = mpcvs.Agent("dfvs")
    bad = dict(obs, rgb=obs["rgb"].astype(np.float32))
    with pytest.raises(ValueError, match=r'obs\["rgb"\] must be a uint8 array of shape \(96, 128, 3\)'):
        agent.act(bad, info)
    bad = dict(obs, depth=obs["depth"][:10])
    with pytest.raises(ValueError, match="depth"):
        agent.act(bad, info)
    with pytest.raises(ValueError, match="intrinsics"):
        agent.act(obs, {k: v for k, v in info.items() if k != "intrinsics"})
    with pytest.raises(TypeError):
        agent.act([obs], info)
    # The valid call still works after the refusals.
    assert agent.act(obs, info).shape == (6,)


def test_a_rust_panic_arrives_as_runtime_error():
    with pytest.raises(RuntimeError, match="internal error in mpcvs.*boom"):
        mpcvs._core._panic("boom")
    # The module still works afterwards.
    assert "dfvs" in mpcvs.agents()
