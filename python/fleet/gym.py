"""A Gymnasium vector environment as the fleet's environment: N sub-environments are N robots.

    import gymnasium as gym
    import fleet
    from fleet.gym import VectorEnvironment

    envs = gym.make_vec("CartPole-v1", num_envs=20, vectorization_mode="sync", max_episode_steps=100)
    env = VectorEnvironment(envs, supervisor=lambda obs, i: int(obs[2] + 0.5 * obs[3] > 0),
                            success=lambda obs, reward, terminated, truncated, info: truncated & ~terminated)
    fleet.run("python/examples/gym_cartpole.ron", environment=env)

How Gymnasium's episode signals become the fleet's:

- ``terminated`` without success is a constraint violation, c(s) = true: the robot idles until
  a human hard-resets it (the fleet's t_R), as the Fleet-DAgger rules say. A ``constraint``
  function of the observations replaces this.
- ``success`` (a function of the step's arrays, or by default the ``is_success`` info key where
  the environment reports one) ends the episode with a soft reset.
- The episode's length is the fleet's horizon: by default the environment's
  ``max_episode_steps``, so that Gymnasium's truncation and the fleet's soft reset coincide.
- Resets are the fleet's: sub-environments are reset through ``reset_mask`` with seeds drawn
  from the run's seed, so a run is reproducible; robots that idle are still stepped by the
  vector environment (it steps all or none) but what happens to them is ignored, and they are
  reset before they move again.
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import numpy as np

__all__ = ["VectorEnvironment"]


class VectorEnvironment:
    """A Gymnasium ``VectorEnv`` with the fleet's :class:`fleet.Environment` protocol.

    ``supervisor(observation, i)`` is the human's policy π_H for robot ``i`` (an action of the
    single action space). ``success(observations, rewards, terminated, truncated, infos)`` and
    ``constraint(observations)`` return N booleans; either may instead be the name of an info key
    the environment reports (``success="is_success"``, ``constraint="unsafe"``). ``name``
    defaults to the environment's id.
    """

    def __init__(
        self,
        envs: Any,
        supervisor: Callable[[np.ndarray, int], Any],
        *,
        success: Optional[Callable[..., Any]] = None,
        constraint: Optional[Callable[[np.ndarray], Any]] = None,
        horizon: Optional[int] = None,
        name: Optional[str] = None,
    ) -> None:
        from gymnasium import spaces

        self.envs = envs
        self.supervisor = supervisor
        self.success = success
        self.constraint = constraint
        self.robots = int(envs.num_envs)
        spec = getattr(envs, "spec", None)
        self.name = name or (spec.id if spec is not None else None)
        if not self.name:
            raise ValueError("name: the environment has no spec id; give a name")
        horizon = horizon if horizon is not None else getattr(spec, "max_episode_steps", None)
        if horizon is None or int(horizon) < 1:
            raise ValueError("horizon: the environment has no max_episode_steps; give the episode length")
        self.horizon = int(horizon)
        observation = envs.single_observation_space
        if not isinstance(observation, spaces.Box):
            raise TypeError(f"observations: a Box space, not {observation}")
        self.observation_dims = int(np.prod(observation.shape))
        action = envs.single_action_space
        if isinstance(action, spaces.Discrete):
            self._action = {"n": int(action.n)}
            self._discrete = True
        elif isinstance(action, spaces.Box):
            self._action = {
                "low": [float(x) for x in np.ravel(action.low)],
                "high": [float(x) for x in np.ravel(action.high)],
            }
            self._discrete = False
        else:
            raise TypeError(f"actions: a Discrete or Box space, not {action}")
        self._action_space = action
        self._observations = np.zeros((self.robots, self.observation_dims), dtype=np.float32)
        self._constraint = np.zeros(self.robots, dtype=bool)

    def spaces(self) -> dict:
        return {
            "robots": self.robots,
            "observation_dims": self.observation_dims,
            "horizon": self.horizon,
            "action": self._action,
        }

    def _info(self, infos: dict, key: str) -> np.ndarray:
        """An info key's N values (false where a sub-environment did not report it)."""
        if key not in infos:
            return np.zeros(self.robots, dtype=bool)
        values = np.asarray(infos[key], dtype=bool)
        return values & np.asarray(infos.get("_" + key, True), dtype=bool)

    def _violated(self, observations: np.ndarray, infos: dict, fallback: np.ndarray) -> np.ndarray:
        if isinstance(self.constraint, str):
            return self._info(infos, self.constraint)
        if self.constraint is not None:
            return np.asarray(self.constraint(observations), dtype=bool)
        return fallback

    def _flat(self, observations: Any) -> np.ndarray:
        return np.ascontiguousarray(np.reshape(observations, (self.robots, self.observation_dims)), dtype=np.float32)

    def reset(self, mask: np.ndarray, seeds: np.ndarray):
        mask = np.asarray(mask, dtype=bool)
        if mask.all():
            observations, infos = self.envs.reset(seed=[int(s) for s in seeds])
        else:
            seed = [int(s) if m else None for s, m in zip(seeds, mask)]
            observations, infos = self.envs.reset(seed=seed, options={"reset_mask": mask})
        observations = self._flat(observations)
        self._observations[mask] = observations[mask]
        fresh = self._violated(self._observations, infos, np.zeros(self.robots, dtype=bool))
        self._constraint[mask] = fresh[mask]
        return self._observations, self._constraint

    def step(self, actions: np.ndarray, moving: np.ndarray):
        if self._discrete:
            batch = np.asarray(actions[:, 0], dtype=np.int64)
        else:
            shape = (self.robots, *self._action_space.shape)
            batch = np.asarray(actions, dtype=self._action_space.dtype).reshape(shape)
        observations, rewards, terminated, truncated, infos = self.envs.step(batch)
        observations = self._flat(observations)
        terminated = np.asarray(terminated, dtype=bool)
        truncated = np.asarray(truncated, dtype=bool)
        if isinstance(self.success, str):
            success = self._info(infos, self.success)
        elif self.success is not None:
            success = np.asarray(self.success(observations, rewards, terminated, truncated, infos), dtype=bool)
        else:
            success = self._info(infos, "is_success")
        violated = self._violated(observations, infos, terminated & ~success)
        moving = np.asarray(moving, dtype=bool)
        self._observations[moving] = observations[moving]
        self._constraint[moving] = violated[moving]
        return self._observations, self._constraint, np.asarray(rewards, dtype=np.float64), success

    def supervise(self, i: int, observation: np.ndarray):
        shaped = np.reshape(observation, self.envs.single_observation_space.shape)
        action = self.supervisor(shaped, i)
        return np.asarray(action, dtype=np.float32).reshape(1, -1)
