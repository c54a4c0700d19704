"""Shared pieces of the package's tests: the repository, the `fleet` binary the command-line
comparisons run, and small Python parts."""

import os
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
SCENES = REPO / "scenes"
EXAMPLES = REPO / "python" / "examples"


@pytest.fixture(scope="session")
def fleet_bin() -> str:
    """The Rust `fleet` binary: FLEET_BIN, or the package's own command."""
    path = os.environ.get("FLEET_BIN") or shutil.which("fleet")
    if not path:
        pytest.fail("no fleet binary: set FLEET_BIN to target/debug/fleet")
    return path


def run_cli(fleet_bin: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([fleet_bin, *args], capture_output=True, text=True, check=False)


def cartpole_supervisor(observation: np.ndarray, i: int) -> int:
    """Pushes the cart under the pole: right when the pole leans (or falls) right."""
    x, x_dot, theta, theta_dot = observation
    return int(theta + 0.5 * theta_dot + 0.05 * x + 0.1 * x_dot > 0)


def balanced(observations, rewards, terminated, truncated, infos):
    """CartPole's success: the episode's time limit reached without a fall."""
    return np.asarray(truncated) & ~np.asarray(terminated)
