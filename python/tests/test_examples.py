"""Every example runs, as a user would run it."""

import os
import subprocess
import sys

import pytest

from conftest import EXAMPLES


def run(name, *args):
    out = subprocess.run(
        [sys.executable, os.path.join(EXAMPLES, name), *args],
        capture_output=True, text=True, timeout=900,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    return out.stdout


def test_random_agent():
    assert "after 100 steps" in run("random_agent.py")


def test_dfvs_numpy_converges():
    out = run("dfvs_numpy.py", "test-kitchen-b")
    assert "converged after" in out


def test_vector_envs():
    assert "reset again: steps [0 0]" in run("vector_envs.py")


@pytest.mark.parametrize("cmd", [["agents"], ["scenes", "--json"]])
def test_console_script(cmd):
    out = subprocess.run([sys.executable, "-m", "mpcvs.cli", *cmd], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout
