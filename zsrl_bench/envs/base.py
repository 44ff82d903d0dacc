"""A thin, uniform wrapper over dm_control environments, as ExORL saw them.

Agents act in [-1, 1]; the wrapper scales actions to the actuator ranges (ExORL's action-scale
wrapper) and returns flat float32 observations.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from zsrl_bench.core.domains import DomainSpec

RewardFn = Callable[[Any], dict[str, float]]
# DomainSpec lives in the torch- and MuJoCo-free domain table; importable from here too
__all__ = ["DomainEnv", "DomainSpec", "RewardFn", "RewardTask", "flatten_observation"]


def flatten_observation(observation: dict[str, np.ndarray], keys: Sequence[str] | None = None
                        ) -> np.ndarray:
    """Concatenate an observation dict (in its own order, or ``keys``) into float32 [o]."""
    names = list(observation) if keys is None else keys
    return np.concatenate([np.asarray(observation[k], dtype=np.float64).ravel() for k in names]
                          ).astype(np.float32)


class DomainEnv:
    """One episode-based environment of a domain/task with the agent-side conventions.

    ``step`` takes an action [a] in [-1, 1] and returns (obs [o] float32, reward, done).
    ``physics_state`` returns ``physics.get_state()`` [p] float64, as ExORL stores it.
    ``scale_actions = False`` passes actions to the physics as given, unclipped (the
    ``replicate_unscaled_actions`` switch: zero-shot-rl's and BREEZE's evaluation).
    """

    scale_actions: bool = True

    def __init__(self, dm_env: Any, spec: DomainSpec, obs_keys: Sequence[str] | None = None):
        self._env = dm_env
        self.spec = spec
        self._obs_keys = obs_keys
        action_spec = dm_env.action_spec()
        self._low = np.asarray(action_spec.minimum, dtype=np.float64)
        self._high = np.asarray(action_spec.maximum, dtype=np.float64)

    @property
    def physics(self) -> Any:
        # Composer environments build a new physics object at every reset: never cache it.
        return self._env.physics

    def scale_action(self, action: np.ndarray) -> np.ndarray:
        """Map [-1, 1] to the actuator range [low, high] (clipping out-of-range values)."""
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        return self._low + (a + 1.0) * 0.5 * (self._high - self._low)

    def reseed(self, seed: int) -> None:
        """Make the next ``reset`` start the episode of ``seed``, as a new env made with that
        seed would: the task's RNG (composer: the environment's) is reseeded."""
        random = getattr(self._env, "random_state", None)  # composer environments
        if random is None:
            random = self._env.task.random  # control.Environment: the task's RandomState
        random.seed(seed)

    def reset(self) -> np.ndarray:
        time_step = self._env.reset()
        return flatten_observation(time_step.observation, self._obs_keys)

    def controls(self, action: np.ndarray) -> np.ndarray:
        """What reaches the actuators for actions [..., a]: ``scale_action``, or the actions as
        given (float64) when ``scale_actions`` is off."""
        if self.scale_actions:
            return self.scale_action(action)
        return np.asarray(action, dtype=np.float64)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool]:
        time_step = self._env.step(self.controls(action))
        obs = flatten_observation(time_step.observation, self._obs_keys)
        return obs, float(time_step.reward or 0.0), bool(time_step.last())

    def physics_state(self) -> np.ndarray:
        return np.asarray(self.physics.get_state(), dtype=np.float64).copy()


class RewardTask:
    """Mixin for dm_control tasks whose reward comes from the domain's reward function."""

    reward_fn: RewardFn
    task_name: str

    def get_reward(self, physics: Any) -> float:
        return self.reward_fn(physics)[self.task_name]
