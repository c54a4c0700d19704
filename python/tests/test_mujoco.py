"""A MuJoCo task of Gymnasium's (from PyPI) as the fleet's environment: continuous actions."""

import gymnasium as gym
import numpy as np

import fleet
from fleet.gym import VectorEnvironment

from conftest import balanced

SCENE = """Scene(
    seed: 4,
    fleet: (robots: 8, humans: 2, min_teleop: 5, hard_reset: 5, steps: 300),
    environment: Python((name: "InvertedPendulum-v5")),
    agent: Learned((
        members: 3,
        hidden: [32, 32],
        batch_size: 32,
        train_after: Some(0),
        pretraining: (demonstrations: 20, policy_steps: 20, constraint_data: 0, critic_steps: 0),
        safety_critic: None,
    )),
    allocation: Cur((order: "CU", uncertainty_threshold: 0.01)),
)
"""


def pd_supervisor(observation, i):
    """Balances the pole: a PD law on the cart's and the pole's positions and speeds."""
    x, theta, x_dot, theta_dot = observation
    return [float(np.clip(x + 10.0 * theta + x_dot + 2.0 * theta_dot, -3.0, 3.0))]


def test_inverted_pendulum_runs_as_a_fleet_with_the_supervisors_continuous_actions(tmp_path):
    scene = tmp_path / "pendulum.ron"
    scene.write_text(SCENE)
    envs = gym.make_vec("InvertedPendulum-v5", num_envs=8, vectorization_mode="sync", max_episode_steps=100)
    env = VectorEnvironment(envs, supervisor=pd_supervisor, success=balanced)
    assert env.spaces()["action"] == {"low": [-3.0], "high": [3.0]}
    summary = fleet.run(scene, out=tmp_path / "run", quiet=True, environment=env)
    assert summary["human_actions"] > 0 and summary["successes"] > 0
    dataset = fleet.load(tmp_path / "run")["dataset"].to_pandas()
    assert len(dataset) == summary["dataset_size"] > 0
    # D holds what the supervisor did at each observation, in the action space's bounds.
    for obs, action in zip(dataset["observation"], dataset["action"]):
        assert abs(action[0] - pd_supervisor(obs.astype(np.float64), 0)[0]) < 1e-3
