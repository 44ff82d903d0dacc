"""Collection policies: small plug-ins that choose actions while a dataset is collected.

A policy is built as ``make_policy(name, spec, seed, preset=None, overrides=None)`` and called as
``policy(obs [o]) -> [a]`` in [-1, 1]; ``observe`` lets learning collectors see every transition.
Policies register with ``@register_policy(name)``; the exploration collectors of
``zsrl_bench.explore`` (rnd, aps, proto, diayn) are loaded on first use.

A policy with a ``config_cls`` (a dataclass of hyperparameters, optionally with ``PRESETS``) is
built as ``cls(spec, seed, cfg)``; one without takes no options. A ``stateful`` policy is
checkpointed by the collector (``state_dict``) and gets its replay back on resume
(``replay_episodes``, ``absorb_episode``); ``extra_keys`` names per-row keys (skills) that the
collector stores beside the five ExORL keys.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np

from zsrl_bench.core.config import build
from zsrl_bench.core.errors import UserError
from zsrl_bench.envs import DomainSpec

# plug-in packages that register more policies when imported, found by name (the exploration
# layer sits above the data layer: it builds on CollectionPolicy, this module never imports it)
_PLUGINS = ("zsrl_bench.explore",)


class CollectionPolicy:
    """Base class: acts on one observation; learning policies also override ``observe``."""

    policy_name: ClassVar[str] = ""  # the registered name (set by register_policy)
    config_cls: ClassVar[type | None] = None  # hyperparameter dataclass; None: no options
    stateful: ClassVar[bool] = False  # True: the collector checkpoints state_dict()

    def __init__(self, spec: DomainSpec, seed: int):
        self.spec = spec
        self.rng = np.random.default_rng(seed)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def observe(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> None:
        """Called after every env step (exploration agents learn here)."""

    def begin_episode(self, episode_index: int) -> None:
        """Called before each episode; a policy reseeds here so episodes do not depend on resume."""

    def extra_keys(self) -> dict[str, int]:
        """Per-row keys stored beside the ExORL five, with their widths (e.g. ``{"skill": 16}``)."""
        return {}

    def row_extras(self) -> dict[str, np.ndarray]:
        """Values of ``extra_keys`` for the action just chosen (float32 [width] each)."""
        return {}

    def hyperparameters(self) -> dict[str, Any]:
        """The policy's resolved hyperparameters (for meta.json)."""
        return {}

    def stats(self) -> dict[str, Any]:
        """Statistics since the last call (intrinsic reward, updates, ...), for progress lines."""
        return {}

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass

    def replay_episodes(self) -> int:
        """How many of the most recent stored episodes the policy wants back on resume."""
        return 0

    def absorb_episode(self, index: int, episode: dict[str, np.ndarray],
                       count_steps: bool) -> None:
        """Take back stored episode ``index`` (resume); ``count_steps``: it was never seen."""


POLICIES: dict[str, Callable[..., CollectionPolicy]] = {}


def register_policy(name: str) -> Callable[[type[CollectionPolicy]], type[CollectionPolicy]]:
    """Class decorator: make a policy available as ``policy=<name>``."""

    def decorate(cls: type[CollectionPolicy]) -> type[CollectionPolicy]:
        POLICIES[name] = cls
        cls.policy_name = name
        return cls

    return decorate


@register_policy("random")
class RandomPolicy(CollectionPolicy):
    """Uniform actions in [-1, 1]^a, as ExORL's ``random`` dataset."""

    def begin_episode(self, episode_index: int) -> None:
        self.rng = np.random.default_rng([self._seed, episode_index])

    def __init__(self, spec: DomainSpec, seed: int):
        super().__init__(spec, seed)
        self._seed = seed

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, self.spec.action_dim).astype(np.float32)


def _load_plugins() -> None:
    for module in _PLUGINS:
        importlib.import_module(module)


def policy_names() -> list[str]:
    _load_plugins()
    return sorted(POLICIES)


def policy_config(name: str, preset: str | None = None,
                  overrides: dict[str, Any] | None = None) -> Any:
    """The config of policy ``name``: defaults, then the preset, then ``overrides`` (None if the
    policy takes no options)."""
    if name not in POLICIES:
        _load_plugins()
    if name not in POLICIES:
        raise UserError(f"unknown policy {name!r}; known: {', '.join(policy_names())}")
    config_cls = getattr(POLICIES[name], "config_cls", None)
    if config_cls is None:
        if preset or overrides:
            raise UserError(f"policy {name!r} takes no preset or agent.* options")
        return None
    presets: dict[str, dict[str, Any]] = getattr(config_cls, "PRESETS", {})
    if preset and preset not in presets:
        raise UserError(f"unknown preset {preset!r} for policy {name}; known: "
                        f"{', '.join(presets) or 'none'}")
    return build(config_cls, presets[preset] if preset else {}, dict(overrides or {}),
                 context=f"agent override for policy {name}")


def make_policy(name: str, spec: DomainSpec, seed: int, preset: str | None = None,
                overrides: dict[str, Any] | None = None) -> CollectionPolicy:
    cfg = policy_config(name, preset, overrides)
    if cfg is None:
        return POLICIES[name](spec, seed)
    return POLICIES[name](spec, seed, cfg)
