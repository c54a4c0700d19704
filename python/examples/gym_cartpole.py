"""Gymnasium's CartPole as a fleet: 16 carts, 2 humans, the fleet's learner and C.U.R.

    pip install ./python gymnasium
    python python/examples/gym_cartpole.py --out runs/gym_cartpole

The vector environment's 16 sub-environments are the robots; the supervisor below is the
humans' policy; a fall is a constraint violation that a human hard-resets; 100 steps balanced is
a success (python/examples/gym_cartpole.ron says the rest).
"""

import argparse
import pathlib

import gymnasium as gym
import numpy as np

import fleet
from fleet.gym import VectorEnvironment

SCENE = pathlib.Path(__file__).resolve().parent / "gym_cartpole.ron"


def supervisor(observation, i):
    """Pushes the cart towards the side the pole leans (and falls) to."""
    x, x_dot, theta, theta_dot = observation
    return int(theta + 0.5 * theta_dot + 0.05 * x + 0.1 * x_dot > 0)


def balanced(observations, rewards, terminated, truncated, infos):
    """Success: the time limit reached without a fall."""
    return np.asarray(truncated) & ~np.asarray(terminated)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/gym_cartpole")
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--trace", action="store_true")
    args = parser.parse_args()
    envs = gym.make_vec("CartPole-v1", num_envs=16, vectorization_mode="sync", max_episode_steps=100)
    env = VectorEnvironment(envs, supervisor=supervisor, success=balanced)
    summary = fleet.run(SCENE, steps=args.steps, out=args.out, trace=args.trace, force=True, environment=env)
    print(f"{summary['successes']} successes, {summary['human_actions']} human actions → {summary['dir']}")
    # The run's tables as Parquet files beside its CSV, for pandas or polars, and in memory.
    for name, path in fleet.export(summary["dir"]).items():
        print(f"{name}: {path}")
    tables = fleet.load(summary["dir"])
    print(tables["metrics"].to_pandas().tail(3) if hasattr(tables["metrics"], "to_pandas") else tables["metrics"])


if __name__ == "__main__":
    main()
