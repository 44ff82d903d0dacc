"""Hydra composition of a command's config: typed schemas, config groups, layers and sweeps.

Each command is a :class:`Schema`: its dataclass, stored in Hydra's ConfigStore as
``zsrl_<command>_schema``, under a primary config ``zsrl_<command>`` whose defaults list is::

    - zsrl_<command>_schema     # the dataclass: field defaults and types
    - _self_
    - <group>: <default>        # config groups, e.g. algorithm: fb (sets the field `algorithm`)
    - zsrl_<command>_layer      # per-run defaults of open fields (e.g. the method's `agent` node)

Hydra's compose API builds it from the command line, so the whole override grammar works
(``key=value``, ``+key=value``, ``~key``, ``++key=value``, lists, interpolation) without Hydra's
output folders or a changed working directory. A *layer* fills a field whose keys depend on
other options (``agent`` depends on ``algorithm``, ``domain``, ``dataset``, ``preset``): a first
composition without that field's overrides reads those options, the layer is computed from it,
and a second composition applies every override on top, so ``agent.lr=`` is an override of an
existing key and an unknown ``agent.foo=`` is refused by name. After composition a layer field
holds only what differs from its layer (the canonical overrides).

Errors become one :class:`~zsrl_bench.core.config.ConfigError` line naming the key and the known
ones. Sweeps (``-m a=1,2 b=range(0,3)``) expand with Hydra's own parser into one override list
per job, as Hydra's basic sweeper does (a cartesian product, in command-line order).
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from typing import Any

from hydra import compose as hydra_compose
from hydra import initialize
from hydra.core.config_store import ConfigStore
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from hydra.errors import HydraException
from hydra.plugins.completion_plugin import CompletionPlugin
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from zsrl_bench.core.config import ConfigError, to_dict

GRAMMAR = "https://hydra.cc/docs/advanced/override_grammar/basic/"


@dataclass(frozen=True)
class Schema:
    """How one command's config composes.

    ``groups``: {group: default option}; choosing an option sets the field of the same name.
    ``options(group)``: every option of a group (for ``glob()`` sweeps, completion and error
    messages; it may import plug-ins, so plain composition does not call it: a chosen option is
    checked by the command that uses it). ``layer(first)``: from the first composition's typed
    config, the values of the fields named in ``layer_keys`` that overrides apply to (e.g.
    {"agent": {...every field of the method...}}). ``positional``: the option that a bare first
    word sets (``zsrl download exorl`` is ``zsrl download source=exorl``).
    """

    name: str
    config_cls: type
    groups: dict[str, str] = field(default_factory=dict)
    options: Callable[[str], list[str]] = lambda group: []
    layer: Callable[[Any], dict[str, Any]] | None = None
    layer_keys: tuple[str, ...] = ()
    positional: str | None = None

    @property
    def primary(self) -> str:
        return f"zsrl_{self.name.replace('-', '_')}"


@dataclass
class Composed:
    """A composed command config: the typed dataclass and the layer it was composed on."""

    config: Any
    layer: dict[str, Any] | None


@dataclass(frozen=True)
class Sweep:
    """A ``-m`` command line expanded: one override list per job, and each swept key's values."""

    jobs: list[list[str]]
    swept: dict[str, list[str]]


def _store(schema: Schema, layer: dict[str, Any] | None, chosen: Sequence[Override] = (),
           every_option: bool = False) -> None:
    """Register the command's nodes; a group gets its default, the options ``chosen`` on the
    command line and, with ``every_option``, all of ``schema.options(group)``."""
    store = ConfigStore.instance()
    store.store(name=f"{schema.primary}_schema", node=schema.config_cls)
    defaults: list[Any] = [f"{schema.primary}_schema", "_self_"]
    for group, default in schema.groups.items():
        names = {default, *(schema.options(group) if every_option else [])}
        names |= {str(o.value()) for o in chosen if o.key_or_group == group
                  and not o.is_sweep_override() and o.value() is not None}
        for option in sorted(names):
            store.store(group=group, name=option, node={group: option}, package="_global_")
        defaults.append({group: default})
    if schema.layer is not None:
        store.store(name=f"{schema.primary}_layer", node=layer or {})
        defaults.append(f"{schema.primary}_layer")
    store.store(name=schema.primary, node={"defaults": defaults})


@contextmanager
def _hydra() -> Iterator[None]:
    """Hydra's compose API, initialised for ConfigStore-only configs (no folder, no chdir)."""
    GlobalHydra.instance().clear()
    with initialize(version_base=None, config_path=None):
        yield


def positional_args(schema: Schema, args: Sequence[str]) -> list[str]:
    """``args`` with a bare first word (no flag, key=value, +/~ override) as ``positional=word``."""
    first = args[0] if args else ""
    if schema.positional and first and "=" not in first and not first.startswith(("-", "+", "~")):
        return [f"{schema.positional}={first}", *args[1:]]
    return list(args)


def _root(override: Override) -> str:
    return override.key_or_group.split(".")[0]


def parse_overrides(args: Sequence[str], parser: OverridesParser | None = None) -> list[Override]:
    """Hydra's parse of ``args``; a malformed one is one line naming it."""
    parser = parser or OverridesParser.create()
    out = []
    for arg in args:
        if "=" not in arg and not arg.startswith("~"):
            raise ConfigError(f"argument {arg!r} is not key=value (e.g. domain=walker; ~key "
                              f"removes a key)")
        try:
            out.extend(parser.parse_overrides([arg]))
        except HydraException as err:
            detail = str(err).splitlines()[0]
            key, _, value = arg.partition("=")
            if re.search(r"\s", value) or not value.isascii():  # e.g. a path with a space
                raise ConfigError(f"cannot parse {arg!r}: a value with spaces or non-ASCII "
                                  f"letters must be quoted: {key}='{value}' (in a shell: "
                                  f"\"{key}='{value}'\")") from None
            raise ConfigError(f"cannot parse {arg!r}: {detail} (the override grammar: {GRAMMAR})"
                              ) from None
    return out


def _chain(err: BaseException) -> list[BaseException]:
    """``err`` and its causes, outermost first."""
    out: list[BaseException] = []
    current: BaseException | None = err
    while current is not None and all(current is not e for e in out):
        out.append(current)
        current = current.__cause__ or current.__context__
    return out


def _messages(err: BaseException) -> list[str]:
    return [str(e) for e in _chain(err)]


def _explain(err: BaseException, schema: Schema, layer: dict[str, Any] | None) -> str:
    """One line for a composition error: the key, what is wrong, the known keys or options."""
    messages = _messages(err)
    text = "\n".join(messages)
    top_level = [f.name for f in fields(schema.config_cls)]

    def known_keys(key: str) -> str:
        root, _, sub = key.partition(".")
        if sub and layer is not None and isinstance(layer.get(root), dict):
            return f"known {root} options: {', '.join(layer[root]) or 'none'}"
        return f"known: {', '.join(top_level)}"

    missing = re.search(r"Could not find '([\w-]+)/([^']*)'", text)
    if missing and missing.group(1) in schema.groups:
        group, value = missing.groups()
        return f"unknown {group} {value!r}; known: {', '.join(schema.options(group))}"
    if "Could not append to config. An item is already at" in text:
        key = re.search(r"already at '([^']+)'", text)
        name = key.group(1) if key else "that key"
        return f"+{name}= adds a new key but {name} exists: set it with {name}=... or ++{name}=..."
    for pattern in (r"Could not override '([^']+)'", r"Key '([^']+)' is not in struct",
                    r"Key '([^']+)' not in '\w+'"):
        unknown = re.search(pattern, text)
        if unknown:
            key = unknown.group(1)
            full = re.search(r"full_key: (\S+)", text)
            if full and pattern != r"Could not override '([^']+)'":
                key = full.group(1)
            return f"unknown option {key!r}; {known_keys(key)}"
    chain = _chain(err)
    omegaconf = [e for e in chain if isinstance(e, OmegaConfBaseException)]
    if omegaconf:  # the value error itself, with the key it concerns
        inner = omegaconf[0]
        first = str(inner).splitlines()[0]
        key = getattr(inner, "full_key", None)
        return f"{key}: {first}" if key and key not in first else first
    merging = re.search(r"Error merging override (.+)", text)
    first = [m for m in messages if m.strip()][-1].splitlines()[0]
    return f"{merging.group(1)}: {first}" if merging else first


def _compose(schema: Schema, args: Sequence[str], layer: dict[str, Any] | None) -> DictConfig:
    try:
        return hydra_compose(config_name=schema.primary, overrides=list(args))
    except (HydraException, OmegaConfBaseException) as err:
        raise ConfigError(_explain(err, schema, layer)) from None


def _typed(schema: Schema, cfg: DictConfig, layer: dict[str, Any] | None) -> Any:
    try:
        return OmegaConf.to_object(cfg)
    except OmegaConfBaseException as err:
        raise ConfigError(_explain(err, schema, layer)) from None


def _check_agent_value(override: Any) -> None:
    """``agent=fb`` reads as a method name; ``agent`` holds per-field method overrides."""
    if override.key_or_group != "agent" or override.is_delete():
        return
    value = override.value()
    if not isinstance(value, dict):
        raise ConfigError(f"agent={override.get_value_element_as_str()}: agent takes the method's "
                          f"fields, agent.<field>=<value> (e.g. agent.batch_size=256); the method "
                          f"itself is algorithm=<name>")


def compose(schema: Schema, args: Sequence[str], full_layer: bool = False) -> Composed:
    """The typed config of one job from its overrides ``args``.

    The layer (when the schema has one) is computed when an override touches a layer field, or
    when ``full_layer`` asks for it (``--cfg job`` shows every field). A layer field of the
    result holds only what differs from the layer.
    """
    parsed = parse_overrides(args)
    for override in parsed:
        if override.is_sweep_override():
            raise ConfigError(f"{override.input_line!r} is a sweep: add -m to run one job per "
                              f"value (zsrl {schema.name} -m ...)")
        _check_key(schema, override)
        _check_agent_value(override)
    held = [o for o in parsed if _root(o) in schema.layer_keys]
    with _hydra():
        _store(schema, None, parsed)
        first_args = [o.input_line for o in parsed if o not in held]
        cfg = _compose(schema, first_args, None)
        if schema.layer is None or not (held or full_layer):
            return Composed(_typed(schema, cfg, None), None)
        layer = schema.layer(_typed(schema, cfg, None))
        for override in held:  # +agent.foo= would add a key the method does not have
            _check_layer_key(override, layer)
        _store(schema, layer, parsed)
        typed = _typed(schema, _compose(schema, list(args), layer), layer)
    for key in schema.layer_keys:
        base = layer.get(key) or {}
        value = getattr(typed, key)
        setattr(typed, key, {k: v for k, v in to_dict_any(value).items() if base.get(k) != v})
    return Composed(typed, layer)


def _check_key(schema: Schema, override: Override) -> None:
    """An override names a field of the command (added with + or not): Hydra's own keys and
    unknown ones are refused by name instead of being dropped."""
    key = override.key_or_group
    root = _root(override)
    if root == "hydra":
        raise ConfigError(f"{key}: Hydra's own options do nothing here (zsrl composes its "
                          f"config without Hydra's output folders); for where runs go use "
                          f"run_dir= or results_root=")
    names = [f.name for f in fields(schema.config_cls)]
    if root not in names and root not in schema.groups:
        raise ConfigError(f"unknown option {key!r}{' (added with +)' if override.is_add() else ''}"
                          f"; known: {', '.join(names)}")


def _check_layer_key(override: Override, layer: dict[str, Any]) -> None:
    root, _, sub = override.key_or_group.partition(".")
    known = layer.get(root)
    if sub and isinstance(known, dict) and sub.split(".")[0] not in known:
        raise ConfigError(f"unknown option {override.key_or_group!r}; known {root} options: "
                          f"{', '.join(known) or 'none'}")


def to_dict_any(value: Any) -> dict[str, Any]:
    """A plain dict of a dict or dataclass value."""
    return dict(value) if isinstance(value, dict) else to_dict(value)


def expand_sweep(schema: Schema, args: Sequence[str]) -> Sweep:
    """One override list per job of a ``-m`` command line (Hydra's sweep syntax: ``a,b``,
    ``range(0,5)``, ``choice(...)``, ``glob(*)`` over a config group's options)."""
    with _hydra():
        _store(schema, None, every_option=True)
        parser = OverridesParser.create(config_loader=GlobalHydra.instance().config_loader())
        parsed = parse_overrides(args, parser)
        axes: dict[str, list[str]] = {}
        swept: dict[str, list[str]] = {}
        for override in parsed:
            key = override.get_key_element()
            if not override.is_sweep_override():
                axes[key] = [override.input_line]
                swept.pop(key, None)
                continue
            if not override.is_discrete_sweep():
                raise ConfigError(f"{override.input_line!r}: only discrete sweeps run here "
                                  f"(a,b  range(0,5)  choice(a,b)  glob(*)); interval() needs "
                                  f"an optimising sweeper")
            try:
                values = list(override.sweep_string_iterator())
            except HydraException as err:
                raise ConfigError(f"{override.input_line!r}: {str(err).splitlines()[0]}"
                                  ) from None
            if not values:
                raise ConfigError(f"{override.input_line!r} selects no value")
            axes[key] = [f"{key}={value}" for value in values]
            swept[key] = values
    jobs = [list(job) for job in itertools.product(*axes.values())]
    return Sweep(jobs, swept)


class _Completer(CompletionPlugin):
    """Hydra's completion logic (config keys, group options, files) for one command; the
    ``zsrl`` CLI prints its own shell script, so only ``_query`` is used."""

    _SCRIPT = "zsrl --shell-completion install=bash"

    def install(self) -> None:
        print(f'eval "$({self._SCRIPT})"')

    def uninstall(self) -> None:
        print("complete -r zsrl")

    @staticmethod
    def provides() -> str:
        return "zsrl"

    @staticmethod
    def help(command: str) -> str:
        return _Completer._SCRIPT

    def query(self, config_name: str | None) -> None:
        print(" ".join(self._query(config_name=config_name, line="")))


def complete(schema: Schema, line: str) -> list[str]:
    """Completions of the last word of ``line`` (the options after ``zsrl <command>``)."""
    words = line.split()
    done = words if line.endswith(" ") or not words else words[:-1]
    layer = None
    if schema.layer is not None:
        try:
            first = compose(schema, [w for w in done if "=" in w and not w.startswith("-")
                                     and w.split("=")[0].lstrip("+~").split(".")[0]
                                     not in schema.layer_keys])
            layer = schema.layer(first.config)
        except Exception:  # an incomplete line: complete without the layer's keys
            layer = None
    with _hydra():
        _store(schema, layer, every_option=True)
        completer = _Completer(GlobalHydra.instance().config_loader())
        try:
            found = completer._query(config_name=schema.primary, line=line)
        except Exception:
            return []
    return [c for c in found if not c.startswith("hydra")]
