"""Perturbations of the loop from Python: the Rust environment's, seeded."""

import numpy as np
import pytest

from conftest import make_small

FORWARD = np.array([0.5, 0, 0, 0, 0, 0], np.float32)


def positions(env, steps, seed=0):
    env.reset(seed=seed)
    out = []
    for _ in range(steps):
        _, _, _, _, info = env.step(FORWARD)
        out.append(info["position_m"].copy())
    return np.array(out)


def test_latency_flies_the_command_late():
    clean = positions(make_small(privileged=True), 6)
    late = positions(make_small(privileged=True, perturb={"latency_steps": 3}), 6)
    start = make_small(privileged=True).reset(seed=0)[1]["position_m"]
    # The first three periods fly zero, then the commands in order.
    np.testing.assert_array_equal(late[:3], np.tile(start, (3, 1)))
    np.testing.assert_allclose(late[3:] - start, clean[:3] - start, atol=1e-9)


def test_calibration_error_reaches_the_agent_not_the_renderer():
    env = make_small(perturb={"calibration_error": 0.1})
    obs, info = env.reset(seed=1)
    true = env.unwrapped.intrinsics
    seen = info["intrinsics"]
    for key in ("fx", "fy", "cx", "cy"):
        assert abs(abs(seen[key] / true[key] - 1.0) - 0.1) < 1e-12, key
    clean, _ = make_small().reset(seed=1)
    np.testing.assert_array_equal(obs["rgb"], clean["rgb"])


def test_image_noise_is_seeded_and_convergence_stays_on_clean_images():
    env = make_small(perturb={"image_noise_std_grey": 8.0, "image_brightness_offset_grey": 10})
    a, ia = env.reset(seed=3)
    b, ib = env.reset(seed=3)
    c, _ = env.reset(seed=4)
    np.testing.assert_array_equal(a["rgb"], b["rgb"])
    assert not np.array_equal(a["rgb"], c["rgb"])
    clean, ic = make_small().reset(seed=3)
    assert not np.array_equal(a["rgb"], clean["rgb"])
    assert ia["photometric_error"] == ic["photometric_error"]


@pytest.mark.parametrize(
    "perturb, error, needle",
    [
        ([("latency_steps", 2)], TypeError, "perturb must be a dict"),
        ({"latency": 2}, ValueError, "unknown field 'latency'"),
        ({"gain_std": "0.1"}, TypeError, "perturb['gain_std'] must be a number"),
        ({"ou_sigma": float("nan")}, ValueError, "must be finite"),
        ({"latency_steps": 1.5}, TypeError, "latency_steps"),
        ({"gain_std": 2.0}, ValueError, "perturb.gain_std"),
        ({"calibration_error": 0.95}, ValueError, "perturb.calibration_error"),
    ],
)
def test_bad_perturbations_name_the_field(perturb, error, needle):
    with pytest.raises(error, match=None) as e:
        make_small(perturb=perturb)
    assert needle in str(e.value)


def test_benchmark_refuses_a_bad_perturbation(tmp_path):
    import mpcvs

    with pytest.raises(ValueError, match="unknown field 'delay'"):
        mpcvs.benchmark(lambda: None, out=tmp_path, perturb={"delay": 1})
