"""The algorithm registry: a method registers its name, config dataclass and agent class."""

from __future__ import annotations

import copy
import importlib
import pkgutil
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

from zsrl_bench.agents.protocol import Agent, MethodConfig
from zsrl_bench.agents.ranges import check_ranges
from zsrl_bench.core.config import build
from zsrl_bench.core.errors import UserError
from zsrl_bench.core.plugins import PLUGIN_PACKAGE, declared_legacy_train, declared_names


@dataclass(frozen=True)
class AlgorithmSpec:
    """What the trainer needs to build a method."""

    name: str
    config_cls: type
    agent_cls: type[Agent]
    description: str
    floor: bool = False  # a baseline that learns nothing (uniform): no learning contract
    # how records written before a train option existed behaved for this method
    legacy_train: Mapping[str, Any] | None = None


_REGISTRY: dict[str, AlgorithmSpec] = {}
_RESOLVED: dict[tuple[Any, ...], MethodConfig] = {}  # method_config's resolved configs
_PLUGINS_LOADED = False

A = TypeVar("A", bound=type)


def register(name: str, config_cls: type, description: str = "", floor: bool = False,
             legacy_train: Mapping[str, Any] | None = None) -> Callable[[A], A]:
    """Class decorator: ``@register("fb", FBConfig, "Forward-backward")`` on an Agent subclass;
    ``floor=True`` marks a baseline that learns nothing (e.g. uniform random actions);
    ``legacy_train``: a literal dict of the train options this method's records written before
    those options existed ran with (``with_legacy_values`` reads it from the source)."""

    if not (isinstance(config_cls, type) and issubclass(config_cls, MethodConfig)):
        raise TypeError(f"algorithm {name!r}: its config {config_cls!r} must be a dataclass "
                        f"deriving from zsrl_bench.agents.protocol.MethodConfig")

    def wrap(agent_cls: A) -> A:
        if not issubclass(agent_cls, Agent):
            raise TypeError(f"algorithm {name!r}: {agent_cls.__name__} must derive from "
                            f"zsrl_bench.agents.protocol.Agent")
        if name in _REGISTRY and _REGISTRY[name].agent_cls is not agent_cls:
            raise ValueError(f"algorithm {name!r} is registered twice "
                             f"({_REGISTRY[name].agent_cls.__module__} and {agent_cls.__module__})")
        _REGISTRY[name] = AlgorithmSpec(name, config_cls, agent_cls, description, floor,
                                        legacy_train)
        return agent_cls

    return wrap


def load_plugins() -> None:
    """Import every module of the ``algorithms`` package so that each registers itself.

    The package is imported by name (a plug-in lookup, like an entry point), so the agent layer
    does not depend on the methods built on it.
    """
    global _PLUGINS_LOADED
    if _PLUGINS_LOADED:
        return
    package = importlib.import_module(PLUGIN_PACKAGE)
    for info in pkgutil.iter_modules(package.__path__):
        if not info.name.startswith("_"):
            importlib.import_module(f"{PLUGIN_PACKAGE}.{info.name}")
    _check_declared()
    _PLUGINS_LOADED = True


def _check_declared() -> None:
    """Every plug-in's name must be readable from its source (``zsrl status`` reads it there,
    without importing torch): a name computed at run time is refused in one line."""
    declared, legacy = declared_names(), declared_legacy_train()
    for name, spec in _REGISTRY.items():
        module = spec.agent_cls.__module__
        if not module.startswith(f"{PLUGIN_PACKAGE}."):
            continue
        if name not in declared:
            raise UserError(f"algorithm {name!r} ({module}): write its name as a string literal, "
                            f'@register("{name}", ...), so that commands which do not import '
                            f"the methods (zsrl status, zsrl report) find it")
        if dict(spec.legacy_train or {}) != legacy.get(name, {}):
            raise UserError(f"algorithm {name!r} ({module}): write legacy_train= as a literal "
                            f"dict in its @register call, so that readers of old records find "
                            f"it without importing the methods")


def names() -> list[str]:
    """Sorted names of every registered algorithm."""
    load_plugins()
    return sorted(_REGISTRY)


def learning_names() -> list[str]:
    """Sorted names of the registered methods that learn (every name but the floors)."""
    return [n for n in names() if not _REGISTRY[n].floor]


def get(name: str) -> AlgorithmSpec:
    """The spec of ``name``; an unknown name raises a one-line error listing the known ones."""
    load_plugins()
    if name not in _REGISTRY:
        known = ", ".join(sorted(_REGISTRY)) or "none"
        raise UserError(f"unknown algorithm {name!r}; known: {known}")
    return _REGISTRY[name]


def build_agent(name: str, cfg: MethodConfig, obs_dim: int, action_dim: int,
                device: str | Any, seed: int, tasks: list[str]) -> Agent:
    """``name``'s agent for a run whose tasks are ``tasks``: a learner that takes the ``task``
    context (a single-task reference) is built with them, every other with its five arguments
    (:class:`~zsrl_bench.agents.protocol.Agent`)."""
    agent_cls = get(name).agent_cls
    extra = {"tasks": list(tasks)} if "task" in agent_cls.contexts else {}
    return agent_cls(cfg, obs_dim, action_dim, device, seed, **extra)


def check_compilable(name: str, compile_update: bool) -> None:
    """``compile_update=true`` on a method whose config states it cannot compile
    (``MethodConfig.COMPILE_UNSUPPORTED``) is one line with its reason."""
    unsupported = get(name).config_cls.COMPILE_UNSUPPORTED
    if compile_update and unsupported:
        raise UserError(f"compile_update=true: {name}'s update cannot run as compiled graphs "
                        f"({unsupported}); run it without the switch")


def method_layers(name: str, domain: str, dataset: str, regime: str,
                  preset: str | None) -> list[dict[str, Any]]:
    """The layers between a method's field defaults and ``agent.*`` overrides: its per-run
    defaults (``for_run``: e.g. BREEZE's per-domain tables, HILP's per-domain gamma), then the
    named preset."""
    config_cls = get(name).config_cls
    presets = config_cls.PRESETS
    if preset and preset not in presets:
        raise UserError(f"unknown preset {preset!r} for {name}; known: "
                        f"{', '.join(presets) or 'none'}")
    return [config_cls.for_run(domain, dataset, regime), presets[preset] if preset else {}]


def method_config(name: str, domain: str, dataset: str, regime: str, preset: str | None,
                  overrides: Mapping[str, Any] | None = None) -> MethodConfig:
    """A method's config for one run: field defaults < per-run defaults < preset < overrides.

    Resolved once per distinct request in a process (the CLI's layer, the trainer and the run's
    identity ask for the same ones); each call gets its own copy."""
    config_cls = get(name).config_cls  # in the key: a name registered anew is another method
    key = (config_cls, domain, dataset, regime, preset,
           repr(sorted(dict(overrides or {}).items())))
    if key not in _RESOLVED:
        layers = method_layers(name, domain, dataset, regime, preset)
        config = build(config_cls, *layers, dict(overrides or {}),
                       context=f"agent override for {name}")
        check_ranges(config)  # e.g. agent.z_dim=0 or agent.gamma=2: one line, before any network
        _RESOLVED[key] = config
    return copy.deepcopy(_RESOLVED[key])

