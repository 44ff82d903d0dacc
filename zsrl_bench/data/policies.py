"""Collection policies: small plug-ins that choose actions while a dataset is collected.

A policy is built as ``make_policy(name, spec, seed)`` and called as ``policy(obs [o]) -> [a]``
in [-1, 1]; ``observe`` lets learning collectors see every transition.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from zsrl_bench.envs import DomainSpec
from zsrl_bench.errors import UserError


class CollectionPolicy:
    """Base class: acts on one observation; learning policies also override ``observe``."""

    def __init__(self, spec: DomainSpec, seed: int):
        self.spec = spec
        self.rng = np.random.default_rng(seed)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def observe(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> None:
        """Called after every env step (exploration agents learn here)."""

    def begin_episode(self, episode_index: int) -> None:
        """Called before each episode; a policy reseeds here so episodes do not depend on resume."""


class RandomPolicy(CollectionPolicy):
    """Uniform actions in [-1, 1]^a, as ExORL's ``random`` dataset."""

    def begin_episode(self, episode_index: int) -> None:
        self.rng = np.random.default_rng([self._seed, episode_index])

    def __init__(self, spec: DomainSpec, seed: int):
        super().__init__(spec, seed)
        self._seed = seed

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, self.spec.action_dim).astype(np.float32)


POLICIES: dict[str, Callable[[DomainSpec, int], CollectionPolicy]] = {"random": RandomPolicy}


def make_policy(name: str, spec: DomainSpec, seed: int) -> CollectionPolicy:
    if name not in POLICIES:
        raise UserError(f"unknown policy {name!r}; known: {', '.join(sorted(POLICIES))}")
    return POLICIES[name](spec, seed)
