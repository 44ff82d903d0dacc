"""The one config builder: typed dataclass configs from layers of values and ``key=value`` args.

Every command (``zsrl train``, ``collect``, ``grid``, ...), the trainer's algorithm config, the
collection policies' configs and grid files are built by :func:`build`: the dataclass's defaults,
then each layer (a dict, or an OmegaConf node such as a loaded YAML file), then hydra-style
``key=value`` overrides, through OmegaConf structured configs. A bad key or value becomes one
:class:`ConfigError` line naming it (and, for an unknown key, the known ones).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import MISSING, field, fields
from typing import Any, TypeVar

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import ConfigKeyError, OmegaConfBaseException

from zsrl_bench.core.errors import UserError, first_line

T = TypeVar("T")


class ConfigError(UserError):
    """A command-line override, config layer or config file is malformed, unknown or mistyped."""


def option(default: Any = MISSING, help: str = "", *,
           factory: Callable[[], Any] | None = None) -> Any:
    """A dataclass field with one line of ``help`` (what ``zsrl <command> --help`` prints).

    ``factory`` makes mutable defaults: ``tasks: list[str] = option(help="...", factory=list)``.
    """
    if not help:
        raise ValueError("every option needs one line of help")
    if factory is not None:
        return field(default_factory=factory, metadata={"help": help})
    return field(default=default, metadata={"help": help})


def option_help(f: Any) -> str:
    """The help line of a dataclass field (``""`` when it has none)."""
    return str(f.metadata.get("help", ""))


def split_overrides(args: Sequence[str]) -> list[str]:
    """Check that every argument is ``key=value``; returns them as a list."""
    for arg in args:
        if "=" not in arg or arg.startswith("="):
            raise ConfigError(f"argument {arg!r} is not key=value (e.g. domain=walker)")
    return list(args)


def build(cls: type[T], *layers: Mapping[str, Any] | DictConfig, overrides: Sequence[str] = (),
          context: str | None = None) -> T:
    """An instance of the dataclass ``cls``: defaults < ``layers`` in order < ``overrides``.

    ``context`` prefixes error messages (the file or the option that the values came from).
    """
    dotlist = split_overrides(overrides)
    try:
        nodes = [layer if isinstance(layer, DictConfig) else OmegaConf.create(dict(layer))
                 for layer in layers]
        merged = OmegaConf.merge(OmegaConf.structured(cls), *nodes,
                                 OmegaConf.from_dotlist(dotlist))
        return OmegaConf.to_object(merged)  # type: ignore[return-value]
    except ConfigKeyError as err:
        known = ", ".join(f.name for f in fields(cls))  # type: ignore[arg-type]
        key = getattr(err, "full_key", None) or str(err).splitlines()[0]
        message = f"unknown option {key!r}; known: {known}"
    except OmegaConfBaseException as err:
        key = getattr(err, "full_key", None)
        first = str(err).splitlines()[0]
        message = f"{key}: {first}" if key and key not in first else first
    except ValueError as err:  # a config's own check (__post_init__), e.g. an unknown policy
        message = first_line(err)
    raise ConfigError(f"{context}: {message}" if context else message) from None


def check_counts(config: Any, keys: Sequence[str]) -> None:
    """Each named option that is set must be >= 1: one line naming key, value and range."""
    for key in keys:
        value = getattr(config, key)
        if value is not None and value < 1:
            raise ConfigError(f"{key}={value}: must be an integer >= 1")


def parse(cls: type[T], args: Sequence[str]) -> T:
    """A command's config from its ``key=value`` arguments."""
    return build(cls, overrides=args)


def to_dict(config: Any) -> dict[str, Any]:
    """A plain dict of a dataclass config (for config.yaml)."""
    return OmegaConf.to_container(OmegaConf.structured(config), resolve=True)  # type: ignore


def to_yaml(config: Any) -> str:
    return OmegaConf.to_yaml(OmegaConf.structured(config))
