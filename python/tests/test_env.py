"""The Gymnasium contract of mpcvs/Servo-v0."""

import hashlib
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mpcvs
from conftest import SCENE, make_small, rollout, run_python


@pytest.mark.parametrize("privileged", [False, True])
def test_check_env_passes_without_warnings(privileged):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(mpcvs.ENV_ID, scene=SCENE, privileged=privileged)
        check_env(env.unwrapped)
        env.close()
    assert [str(w.message) for w in caught] == []


def test_spaces_follow_the_config():
    env = gym.make(mpcvs.ENV_ID, scene=SCENE)
    a = env.action_space
    assert a.shape == (6,) and a.dtype == np.float32
    np.testing.assert_array_equal(a.high, np.ones(6, np.float32))
    np.testing.assert_array_equal(a.low, -np.ones(6, np.float32))
    assert set(env.observation_space.spaces) == {"rgb", "goal_rgb", "executed"}
    assert env.observation_space["rgb"].shape == (384, 512, 3)
    p = gym.make(mpcvs.ENV_ID, scene=SCENE, privileged=True, width=64, height=48)
    spaces = p.observation_space.spaces
    assert set(spaces) == {
        "rgb", "goal_rgb", "executed", "depth", "goal_depth", "flow_to_goal", "flow_valid"
    }
    assert spaces["flow_to_goal"].shape == (48, 64, 2)
    assert spaces["depth"].dtype == np.float32 and spaces["flow_valid"].dtype == np.uint8
    obs, info = p.reset(seed=0)
    assert obs in p.observation_space
    k = info["intrinsics"]
    assert (k["width"], k["height"]) == (64, 48)
    assert k["cx"] == 32.0 and k["cy"] == 24.0 and abs(k["fx"] - 32.0) < 1e-9


def test_info_reports_what_the_contract_lists():
    env = make_small(privileged=True)
    _, info = env.reset(seed=0)
    for key in [
        "photometric_error", "t_error_m", "r_error_deg", "converged", "collision",
        "step", "dt_s", "intrinsics", "reason", "executed", "position_m",
        "quaternion_wxyz", "goal_position_m", "goal_quaternion_wxyz",
    ]:
        assert key in info, key
    assert info["step"] == 0 and info["dt_s"] == 1.0 / 240.0 and info["reason"] is None
    q = info["quaternion_wxyz"]
    assert abs(np.dot(q, q) - 1.0) < 1e-12
    # Without privilege, no pose.
    _, info = make_small().reset(seed=0)
    assert "position_m" not in info and "t_error_m" in info


def _digest(trace):
    h = hashlib.sha256()
    for obs, reward, info in trace:
        for key in sorted(obs):
            h.update(key.encode())
            h.update(np.ascontiguousarray(obs[key]).tobytes())
        h.update(np.float64(reward).tobytes())
        h.update(np.float64(info["photometric_error"]).tobytes())
    return h.hexdigest()


def test_same_seed_same_observations_bit_for_bit():
    env = make_small(privileged=True, noise_sigma=0.1)
    a = _digest(rollout(env, seed=7, steps=15))
    b = _digest(rollout(env, seed=7, steps=15))
    c = _digest(rollout(env, seed=8, steps=15))
    assert a == b, "the same seed and actions must give the same episode"
    assert a != c, "another seed draws other actuation noise"


def test_seedless_resets_follow_the_seeded_generator():
    env = make_small(noise_sigma=0.1)
    env.reset(seed=3)
    first = _digest(rollout_from_reset(env))
    env.reset(seed=3)
    second = _digest(rollout_from_reset(env))
    assert first == second


def rollout_from_reset(env):
    obs, info = env.reset()
    trace = [(obs, 0.0, info)]
    for _ in range(5):
        obs, r, *_rest, info = env.step(np.full(6, 0.2, np.float32))
        trace.append((obs, r, info))
    return trace


DIGEST_SCRIPT = """
import hashlib, numpy as np, gymnasium as gym, mpcvs
env = gym.make(mpcvs.ENV_ID, scene="test-kitchen-b", privileged=True, width=160, height=120,
               noise_sigma=0.1)
obs, info = env.reset(seed=5)
h = hashlib.sha256()
rng = np.random.default_rng(0)
for _ in range(10):
    obs, r, te, tr, info = env.step(rng.uniform(-0.5, 0.5, 6))
    for k in sorted(obs):
        h.update(np.ascontiguousarray(obs[k]).tobytes())
    h.update(np.float64(r).tobytes())
print(h.hexdigest())
"""


def test_thread_count_does_not_change_the_episode():
    one = run_python(DIGEST_SCRIPT, env={"RAYON_NUM_THREADS": "1"})
    three = run_python(DIGEST_SCRIPT, env={"RAYON_NUM_THREADS": "3"})
    assert one == three


def test_reward_is_the_decrease_of_the_photometric_error(small_env):
    _, info = small_env.reset(seed=0)
    previous, total = info["photometric_error"], 0.0
    for _ in range(5):
        _, reward, _, _, info = small_env.step(np.array([0.3, 0, 0.2, 0, 0.1, 0], np.float32))
        assert isinstance(reward, float)
        assert reward == (previous - info["photometric_error"]) / 500.0
        previous = info["photometric_error"]
        total += reward


def test_collision_terminates():
    env = make_small(max_steps=100000)
    env.reset(seed=0)
    forward = np.array([0, 0, 1, 0, 0, 0], np.float32)
    while True:
        _, _, terminated, truncated, info = env.step(forward)
        if terminated or truncated:
            break
    assert terminated and not truncated
    assert info["reason"] == "collision" and info["collision"] and not info["converged"]


def test_step_limit_truncates():
    env = make_small(max_steps=3)
    env.reset(seed=0)
    for _ in range(3):
        _, _, terminated, truncated, info = env.step(np.zeros(6, np.float32))
    assert truncated and not terminated and info["reason"] == "step-limit"


def test_reset_options_switch_the_episode(small_env):
    _, first = small_env.reset(seed=0)
    assert small_env.unwrapped.scene == SCENE and small_env.unwrapped.episode == 0
    train = mpcvs.scenes("train")[0]
    _, other = small_env.reset(seed=0, options={"scene": train, "episode": 2})
    assert small_env.unwrapped.scene == train and small_env.unwrapped.episode == 2
    assert other["photometric_error"] != first["photometric_error"]
    # A plain reset keeps the episode; a scene alone starts at its episode 0.
    _, again = small_env.reset()
    assert again["photometric_error"] == other["photometric_error"]
    _, zero = small_env.reset(options={"scene": train})
    assert small_env.unwrapped.episode == 0
    _, back = small_env.reset(options={"scene": SCENE, "episode": 0})
    assert back["photometric_error"] == first["photometric_error"]
    assert zero["photometric_error"] != other["photometric_error"]


def test_observations_reach_numpy_without_copies_of_the_image():
    env = make_small(privileged=True)
    obs, _ = env.reset(seed=0)
    # Buffers moved from Rust are owned by their Rust container, not copied
    # into numpy-owned memory.
    for key in ["rgb", "depth"]:
        assert not obs[key].flags.owndata and obs[key].base is not None, key
    obs2, *_ = env.step(np.zeros(6, np.float32))
    for key in obs:
        assert not np.shares_memory(obs[key], obs2[key]), key


def test_render_shows_current_goal_and_difference():
    env = make_small(render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (96, 3 * 128, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(frame[:, :128], obs["rgb"])
    np.testing.assert_array_equal(frame[:, 128:256], obs["goal_rgb"])
    diff = np.abs(obs["rgb"].astype(int) - obs["goal_rgb"].astype(int)).astype(np.uint8)
    np.testing.assert_array_equal(frame[:, 256:], diff)
    plain = make_small()
    plain.reset(seed=0)
    assert plain.render() is None


def test_record_video_writes_a_file(tmp_path):
    pytest.importorskip("moviepy")
    env = gym.wrappers.RecordVideo(
        make_small(render_mode="rgb_array", max_steps=12),
        video_folder=str(tmp_path / "videos"),
        episode_trigger=lambda e: True,
        disable_logger=True,
    )
    env.reset(seed=0)
    done = False
    while not done:
        *_, terminated, truncated, _ = env.step(np.zeros(6, np.float32))
        done = terminated or truncated
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 0


GIL_SCRIPT = """
import threading, time, numpy as np, gymnasium as gym, mpcvs
env = gym.make(mpcvs.ENV_ID, scene="test-kitchen-b", privileged=True)
env.reset(seed=0)
count, stop = [0], threading.Event()
def spin():
    while not stop.is_set():
        count[0] += 1
t = threading.Thread(target=spin)
t.start(); time.sleep(0.3)
c0, t0 = count[0], time.perf_counter(); time.sleep(0.3)
alone = (count[0] - c0) / (time.perf_counter() - t0)
c0, t0 = count[0], time.perf_counter()
for _ in range(40):
    env.step(np.zeros(6, np.float32))
during = (count[0] - c0) / (time.perf_counter() - t0)
stop.set(); t.join()
print(during / alone)
"""


def test_the_gil_is_released_while_rust_steps():
    # One Rust thread, so a second core is free for the Python thread: with
    # the GIL held, it would stop for the whole of each step.
    ratio = float(run_python(GIL_SCRIPT, env={"RAYON_NUM_THREADS": "1"}))
    assert ratio > 0.5, f"the Python thread ran at {ratio:.2f} of its speed during steps"


def test_vector_env_steps_and_resets():
    envs = gym.vector.AsyncVectorEnv(
        [lambda: make_small(), lambda: make_small(scene="test-office-a")]
    )
    obs, info = envs.reset(seed=[0, 1])
    assert obs["rgb"].shape == (2, 96, 128, 3)
    envs.action_space.seed(0)
    for _ in range(5):
        obs, reward, terminated, truncated, info = envs.step(0.1 * envs.action_space.sample())
    assert reward.shape == (2,) and list(info["step"]) == [5, 5]
    obs, info = envs.reset(seed=[2, 3])
    assert list(info["step"]) == [0, 0]
    envs.close()
