"""Your own reward: a Python function that scores a state, loaded by name.

``reward=<module>:<function>`` (an importable module, or a path to a ``.py`` file) names one
of two kinds of function:

- ``f(physics) -> float``: a state's reward from the dm_control physics (derived quantities up
  to date), the way every shipped task is written (``zsrl_bench/envs/walker.py`` ...); relabelled
  from the stored physics states;
- ``f(obs, action, next_obs) -> float``: a transition's reward from flat observations [o], the
  action [a] in [-1, 1] and the next observation [o].

A function that does not import, takes another number of arguments, or returns something that
is not a finite number is a one-line error naming it.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from zsrl_bench.core.errors import UserError

KINDS = {1: "physics", 3: "transition"}  # number of parameters -> what the function reads


@dataclass(frozen=True)
class CustomReward:
    """A loaded reward function: ``name`` (``module:function``), ``kind`` (physics or
    transition) and the function itself."""

    name: str
    kind: str
    fn: Callable[..., Any]
    source: str = ""  # the module's resolved file (or its name): what tells two same names apart

    @property
    def label(self) -> str:
        """A file-name-safe label (``my_rewards.py:far_left`` -> ``my_rewards-far_left``)."""
        stem = Path(self.name.rpartition(":")[0]).stem or self.name.rpartition(":")[0]
        return f"{stem}-{self.name.rpartition(':')[2]}"

    @property
    def key(self) -> str:
        """``label`` and 8 hex digits of the module file's resolved path: the name of its output
        folders, so two files of one name in two folders never share one."""
        digest = hashlib.sha1((self.source or self.name).encode()).hexdigest()[:8]
        return f"{self.label}-{digest}"

    def _checked(self, value: Any) -> float:
        try:
            number = float(np.asarray(value, dtype=np.float64).reshape(()))
        except (TypeError, ValueError):
            raise UserError(f"reward={self.name} returned {value!r}: it must return one number "
                            f"per state") from None
        if not math.isfinite(number):
            raise UserError(f"reward={self.name} returned {number}: rewards must be finite; "
                            f"guard the division or the log that made it")
        return number

    def of_physics(self, physics: Any) -> float:
        return self._checked(self._call(physics))

    def of_transition(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> float:
        return self._checked(self._call(obs, action, next_obs))

    def _call(self, *args: Any) -> Any:
        try:
            return self.fn(*args)
        except UserError:
            raise
        except Exception as err:  # noqa: BLE001 - the user's function: say which and why
            detail = " ".join(str(err).split())[:160] or type(err).__name__
            raise UserError(f"reward={self.name} raised {type(err).__name__}: {detail}"
                            ) from None


def _import(module_name: str, where: str) -> Any:
    path = Path(module_name)
    try:
        if module_name.endswith(".py"):
            if not path.is_file():
                raise FileNotFoundError(f"no file {path}")
            spec = importlib.util.spec_from_file_location(f"zsrl_reward_{path.stem}", path)
            if spec is None or spec.loader is None:
                raise ImportError(f"cannot load {path}")
            module = importlib.util.module_from_spec(spec)
            sys.modules[spec.name] = module
            spec.loader.exec_module(module)
            return module
        return importlib.import_module(module_name)
    except (Exception, SystemExit) as err:  # noqa: BLE001 - any failure to import: one line
        detail = " ".join(str(err).split())[:160] or type(err).__name__
        raise UserError(f"{where}: module {module_name!r} does not import "
                        f"({type(err).__name__}: {detail}); give <module>:<function> with an "
                        f"importable module or a path to a .py file") from None


def _kind(fn: Callable[..., Any], where: str, name: str) -> str:
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        raise UserError(f"{where}: cannot read the signature of {name!r}") from None
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
                  and p.default is p.empty]
    if len(positional) not in KINDS:
        raise UserError(f"{where}: {name!r} takes {len(positional)} arguments; a reward "
                        f"takes (physics) or (obs, action, next_obs)")
    return KINDS[len(positional)]


def as_reward(reward: str | Callable[..., Any] | CustomReward) -> CustomReward:
    """A reward given as ``<module>:<function>``, a function, or already loaded."""
    if isinstance(reward, CustomReward):
        return reward
    if isinstance(reward, str):
        return load_reward(reward)
    if not callable(reward):
        raise UserError(f"reward={reward!r}: give a function or <module>:<function>")
    name = f"{getattr(reward, '__module__', '')}:{getattr(reward, '__qualname__', 'reward')}"
    code = getattr(reward, "__code__", None)
    source = f"{code.co_filename}:{code.co_firstlineno}" if code is not None else name
    return CustomReward(name, _kind(reward, f"reward={name}", name), reward, source)


def load_reward(spec: str, key: str = "reward") -> CustomReward:
    """The function ``spec`` names (``<module>:<function>``, the module a dotted name or a path
    to a ``.py`` file)."""
    module_name, sep, function = str(spec).rpartition(":")
    where = f"{key}={spec}"
    if not sep or not module_name or not function:
        raise UserError(f"{where}: give <module>:<function>, e.g. {key}=my_rewards.py:far_left")
    module = _import(module_name, where)
    fn = getattr(module, function, None)
    if not callable(fn):
        raise UserError(f"{where}: {module_name!r} has no function {function!r}")
    source = getattr(module, "__file__", None)
    return CustomReward(str(spec), _kind(fn, where, function), fn,
                        str(Path(source).resolve()) if source else module_name)
