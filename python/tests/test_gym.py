"""Gymnasium's CartPole vector environment as the fleet's environment, and a NumPy agent."""

import json

import gymnasium as gym
import numpy as np
import pytest

import fleet
from fleet.gym import VectorEnvironment

from conftest import EXAMPLES, balanced, cartpole_supervisor

ROBOTS = 16


def cartpole(robots=ROBOTS, horizon=100):
    envs = gym.make_vec("CartPole-v1", num_envs=robots, vectorization_mode="sync", max_episode_steps=horizon)
    return VectorEnvironment(envs, supervisor=cartpole_supervisor, success=balanced)


def per_window(metrics_csv, column, window):
    """A cumulative metrics.csv column as its increase in each window of steps."""
    rows = [line.split(",") for line in metrics_csv.read_text().splitlines()[1:]]
    total = [int(r[column]) for r in rows]
    ends = list(range(window - 1, len(total), window))
    return [total[e] - (total[e - window] if e >= window else 0) for e in ends]


def test_cartpole_learns_under_cur(tmp_path):
    out = tmp_path / "run"
    summary = fleet.run(EXAMPLES / "gym_cartpole.ron", out=out, trace=True, quiet=True, environment=cartpole())
    assert summary["human_actions"] > 0
    successes = per_window(out / "metrics.csv", 1, 300)
    falls = per_window(out / "metrics.csv", 3, 300)
    assert len(successes) == 3
    # Learning from the humans' interventions: more successes and fewer falls at the end.
    assert successes[-1] > successes[0] and falls[-1] < falls[0], (successes, falls)
    # The rules on this scene's trace are checked by the Rust suite's own checker
    # (tests/suite/python.rs runs python/examples/gym_cartpole.py); here, what the trace says
    # of the humans agrees with the metrics.
    lines = [json.loads(line) for line in (out / "trace.jsonl").read_text().splitlines()]
    assert len(lines) == 900
    helped = sum(sum(1 for h in line["human_of"] if h >= 0) for line in lines)
    assert helped == summary["human_actions"]
    assert all(len({h for h in line["human_of"] if h >= 0}) == sum(1 for h in line["human_of"] if h >= 0) <= 2 for line in lines)


def test_the_same_seed_gives_the_same_bytes(tmp_path):
    small = {"fleet.steps": 80}
    for k in (1, 2):
        fleet.run(EXAMPLES / "gym_cartpole.ron", overrides=small, out=tmp_path / f"r{k}", quiet=True, environment=cartpole())
    assert (tmp_path / "r1" / "metrics.csv").read_bytes() == (tmp_path / "r2" / "metrics.csv").read_bytes()
    assert (tmp_path / "r1" / "human_data.bin").read_bytes() == (tmp_path / "r2" / "human_data.bin").read_bytes()


class LinearAgent:
    """A NumPy policy: a fixed linear controller with a small learned correction, its
    uncertainty the distance of the pole from upright."""

    name = "numpy-linear"

    def __init__(self):
        self.weights = np.array([0.05, 0.1, 1.0, 0.5], dtype=np.float32)
        self.pairs = 0
        self.trained = []
        self.pretrained = None

    def act(self, observations):
        return (observations @ self.weights > 0).astype(np.float32).reshape(-1, 1)

    def estimate(self, observations, actions):
        return {"uncertainty": np.abs(observations[:, 2]) * 5.0}

    def observe(self, step):
        self.pairs += int(np.sum(step["teleop"]))

    def train(self, t):
        self.trained.append(t)
        return 1

    def pretrain(self, observations, actions):
        self.pretrained = (observations.shape, actions.shape)


AGENT_SCENE = """Scene(
    seed: 2,
    fleet: (robots: 16, humans: 2, min_teleop: 5, hard_reset: 5, steps: 120),
    environment: Python((name: "CartPole-v1")),
    agent: Python((name: "numpy-linear", demonstrations: 50)),
    allocation: Cur((order: "CU", uncertainty_threshold: 0.05)),
)
"""


def test_a_numpy_policy_is_the_fleets_agent(tmp_path):
    scene = tmp_path / "agent.ron"
    scene.write_text(AGENT_SCENE)
    agent = LinearAgent()
    summary = fleet.run(scene, out=tmp_path / "run", quiet=True, environment=cartpole(), agent=agent)
    assert agent.trained == list(range(120))
    assert agent.pretrained == ((50, 4), (50, 1))
    # Every human-labelled pair the agent saw is in D, and D is the run's.
    assert agent.pairs == summary["dataset_size"] > 0
    assert summary["successes"] > 0


class Broken(LinearAgent):
    def train(self, t):
        if t == 30:
            raise RuntimeError("the agent's own bug")
        return 0


def test_an_exception_in_python_stops_the_run_and_is_raised(tmp_path):
    scene = tmp_path / "agent.ron"
    scene.write_text(AGENT_SCENE)
    with pytest.raises(RuntimeError, match="the agent's own bug"):
        fleet.run(scene, out=tmp_path / "run", quiet=True, environment=cartpole(), agent=Broken())
    # Nothing of a finished run: the work directory keeps the steps before the failing one.
    assert not (tmp_path / "run").exists()
    rows = (tmp_path / "run.incomplete" / "metrics.csv").read_text().splitlines()
    assert len(rows) == 31  # the header and steps 0..29


def test_a_python_scene_without_its_object_says_what_to_give(tmp_path):
    with pytest.raises(fleet.SceneError) as raised:
        fleet.check(EXAMPLES / "gym_cartpole.ron")
    assert raised.value.field == "environment.name"
    assert "environment=" in str(raised.value)
    other = VectorEnvironment(
        gym.make_vec("CartPole-v1", num_envs=3, vectorization_mode="sync", max_episode_steps=100),
        supervisor=cartpole_supervisor,
    )
    with pytest.raises(fleet.SceneError, match="3 robots"):
        fleet.check(EXAMPLES / "gym_cartpole.ron", environment=other)


def test_eval_rolls_the_supervisor_out_on_the_vector_environment():
    report = fleet.eval(EXAMPLES / "gym_cartpole.ron", policy="supervisor", episodes=16, environment=cartpole())
    assert report["episodes"] == 16
    assert report["success_rate"] > 0.9


def test_eval_rolls_a_python_agent_out_alone(tmp_path):
    scene = tmp_path / "agent.ron"
    scene.write_text(AGENT_SCENE)
    agent = LinearAgent()
    report = fleet.eval(scene, policy="agent", episodes=16, environment=cartpole(), agent=agent)
    assert report["episodes"] == 16
    # The linear controller balances every cart for the time limit; no human helps in eval.
    assert report["success_rate"] == 1.0 and report["violations"] == 0
    assert agent.pretrained == ((50, 4), (50, 1))
    with pytest.raises(ValueError, match="at most"):
        fleet.eval(scene, policy="agent", episodes=17, environment=cartpole(), agent=LinearAgent())


class Drift(gym.Env):
    """A point on a line that drifts right; it reports being unsafe (past 0.8) and at its goal
    (near 0) in its info, and never terminates itself."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(-2.0, 2.0, (1,), np.float32)
        self.action_space = gym.spaces.Discrete(3)
        self.x = 0.0

    def _info(self):
        return {"unsafe": self.x > 0.8, "is_success": abs(self.x) < 0.05}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = float(self.np_random.uniform(0.3, 0.6))
        return np.array([self.x], np.float32), self._info()

    def step(self, action):
        self.x = float(np.clip(self.x + 0.1 * (int(action) - 1) + 0.05, -2.0, 2.0))
        return np.array([self.x], np.float32), 0.0, False, False, self._info()


def test_constraint_and_success_from_info_keys(tmp_path):
    envs = gym.vector.SyncVectorEnv([Drift for _ in range(4)])
    env = VectorEnvironment(envs, supervisor=lambda obs, i: 0, constraint="unsafe", success="is_success",
                            horizon=50, name="drift")
    scene = tmp_path / "drift.ron"
    scene.write_text("""Scene(
    seed: 3,
    fleet: (robots: 4, humans: 1, min_teleop: 3, hard_reset: 4, steps: 120),
    environment: Python((name: "drift")),
    agent: Python((name: "numpy-linear")),
    allocation: Cur((order: "C")),
)""")

    class Stay(LinearAgent):
        def act(self, observations):
            # Robots 0 and 1 drift right into "unsafe"; 2 and 3 go left to the goal.
            return np.array([[1.0], [1.0], [0.0], [0.0]], np.float32)

        def estimate(self, observations, actions):
            return {}

    summary = fleet.run(scene, out=tmp_path / "run", trace=True, quiet=True, environment=env, agent=Stay())
    lines = [json.loads(line) for line in (tmp_path / "run" / "trace.jsonl").read_text().splitlines()]
    # The info key is the constraint: robots drift past 0.8, violate, and humans reset them.
    assert summary["violations"] > 0 and summary["hard_resets"] > 0
    assert any(any(line["constraint"]) for line in lines)
    # Robots 2 and 3 reach the goal: successes come from the other info key; 0 and 1 never do.
    assert summary["successes"] > 0
    assert not any(line["success"][0] or line["success"][1] for line in lines)
    assert not any(line["constraint"][2] or line["constraint"][3] for line in lines)
