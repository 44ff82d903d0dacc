"""Typed command configs from hydra-style ``key=value`` arguments (OmegaConf structured configs)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields
from typing import Any, TypeVar

from omegaconf import OmegaConf
from omegaconf.errors import ConfigKeyError, OmegaConfBaseException

from zsrl_bench.errors import UserError

T = TypeVar("T")


class ConfigError(UserError):
    """A command-line override is malformed, unknown or of the wrong type."""


def split_overrides(args: Sequence[str]) -> list[str]:
    for arg in args:
        if "=" not in arg or arg.startswith("="):
            raise ConfigError(f"argument {arg!r} is not key=value (e.g. domain=walker)")
    return list(args)


def parse(cls: type[T], args: Sequence[str], known_extra: Sequence[str] = ()) -> T:
    """Build ``cls`` (a dataclass) from ``key=value`` overrides; bad keys list the known ones."""
    overrides = split_overrides(args)
    try:
        merged = OmegaConf.merge(OmegaConf.structured(cls), OmegaConf.from_dotlist(overrides))
        return OmegaConf.to_object(merged)  # type: ignore[return-value]
    except ConfigKeyError as err:
        known = ", ".join(f.name for f in fields(cls))  # type: ignore[arg-type]
        key = getattr(err, "full_key", None) or str(err).splitlines()[0]
        raise ConfigError(f"unknown option {key!r}; known: {known}") from None
    except OmegaConfBaseException as err:
        raise ConfigError(str(err).splitlines()[0]) from None


def to_dict(config: Any) -> dict[str, Any]:
    """A plain dict of a dataclass config (for config.yaml)."""
    return OmegaConf.to_container(OmegaConf.structured(config), resolve=True)  # type: ignore


def to_yaml(config: Any) -> str:
    return OmegaConf.to_yaml(OmegaConf.structured(config))
