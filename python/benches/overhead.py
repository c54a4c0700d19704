"""The framework's cost per fleet step around a Python vector environment and a Python policy.

    pip install ./python gymnasium        # a release build
    python python/benches/overhead.py [--robots 100] [--steps 300] [--repeats 5]

Side by side, in turns: the fleet's run of CartPole's vector environment (N sub-environments)
with a NumPy agent, M = N/10 humans and C.U.R.; and a plain Python loop making the same calls
into the same environment and agent (act, estimate, step, the resets, observe, train) with no
fleet around them. The difference per step is what the framework adds: the step order, the
allocator, the dataset, the metrics and files, and the crossings between Rust and Python.
"""

import argparse
import pathlib
import statistics
import tempfile
import time

import gymnasium as gym
import numpy as np

import fleet
from fleet.gym import VectorEnvironment

SCENE = """Scene(
    seed: 1,
    fleet: (robots: {robots}, humans: {humans}, min_teleop: 5, hard_reset: 5, steps: {steps}),
    environment: Python((name: "CartPole-v1")),
    agent: Python((name: "numpy-linear")),
    allocation: Cur((order: "CU", uncertainty_threshold: 0.05)),
)
"""


def supervisor(observation, i):
    x, x_dot, theta, theta_dot = observation
    return int(theta + 0.5 * theta_dot + 0.05 * x + 0.1 * x_dot > 0)


def balanced(observations, rewards, terminated, truncated, infos):
    return np.asarray(truncated) & ~np.asarray(terminated)


class LinearAgent:
    """A NumPy policy that counts the humans' pairs it is shown."""

    name = "numpy-linear"

    def __init__(self):
        self.weights = np.array([0.05, 0.1, 1.0, 0.5], dtype=np.float32)
        self.pairs = 0

    def act(self, observations):
        return (observations @ self.weights > 0).astype(np.float32).reshape(-1, 1)

    def estimate(self, observations, actions):
        return {"uncertainty": np.abs(observations[:, 2]) * 5.0}

    def observe(self, step):
        self.pairs += int(np.sum(step["teleop"]))

    def train(self, t):
        return 0


def environment(robots):
    envs = gym.make_vec("CartPole-v1", num_envs=robots, vectorization_mode="sync", max_episode_steps=100)
    return VectorEnvironment(envs, supervisor=supervisor, success=balanced)


def alone(robots, steps):
    """The same calls with no fleet: seconds for `steps` steps."""
    env, agent = environment(robots), LinearAgent()
    rng = np.random.default_rng(1)
    everyone = np.ones(robots, dtype=bool)
    observations, constraint = env.reset(everyone, rng.integers(0, 2**32, robots, dtype=np.uint64))
    elapsed = np.zeros(robots, dtype=np.int64)
    started = time.perf_counter()
    for t in range(steps):
        actions = agent.act(observations)
        agent.estimate(observations, actions)
        for i in range(robots // 10):  # the humans' supervisor calls
            actions[i, 0] = env.supervise(i, observations[i])[0, 0]
        before = observations.copy()
        observations, constraint, reward, success = env.step(actions, everyone)
        elapsed += 1
        done = success | constraint | (elapsed >= env.horizon)
        agent.observe({"robots": np.arange(robots), "teleop": np.arange(robots) < robots // 10, "constraint": constraint,
                       "success": success, "done": done, "observations": before, "actions": actions,
                       "next_observations": observations})
        agent.train(t)
        if done.any():
            observations, constraint = env.reset(done, rng.integers(0, 2**32, robots, dtype=np.uint64))
            elapsed[done] = 0
    return time.perf_counter() - started


def with_fleet(robots, steps, scene):
    """The fleet's run: seconds of its step loop (setup excluded), and its summary."""
    with tempfile.TemporaryDirectory() as out:
        summary = fleet.run(scene, out=pathlib.Path(out) / "run", quiet=True, environment=environment(robots), agent=LinearAgent())
    return summary["wall_seconds"], summary


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=100)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as d:
        scene = pathlib.Path(d) / "overhead.ron"
        scene.write_text(SCENE.format(robots=args.robots, humans=max(1, args.robots // 10), steps=args.steps))
        base, framed = [], []
        for _ in range(args.repeats):
            base.append(alone(args.robots, args.steps))
            seconds, summary = with_fleet(args.robots, args.steps, scene)
            framed.append(seconds)
    b, f = statistics.median(base), statistics.median(framed)
    per_step = lambda s: 1e3 * s / args.steps  # noqa: E731
    print(f"N = {args.robots}, {args.steps} steps, {args.repeats} runs each, medians:")
    print(f"  environment and policy alone: {per_step(b):.3f} ms/step (runs: {', '.join(f'{per_step(x):.3f}' for x in base)})")
    print(f"  in the fleet:                 {per_step(f):.3f} ms/step (runs: {', '.join(f'{per_step(x):.3f}' for x in framed)})")
    print(f"  the fleet adds {per_step(f - b):.3f} ms/step: {f / b:.3f}× the environment's and policy's own time")
    print(f"  (last run: {summary['human_actions']} human actions, {summary['successes']} successes)")


if __name__ == "__main__":
    main()
