"""``zsrl <command> --help``: every option with its one line of help and its default."""

from __future__ import annotations

from dataclasses import MISSING, fields, is_dataclass
from typing import Any

from zsrl_bench.core.config import option_help
from zsrl_bench.launch.grid import override_value


def _default(f: Any) -> Any:
    if f.default_factory is not MISSING:
        return f.default_factory()
    return f.default


def option_lines(config_cls: type, names: list[str] | None = None) -> list[str]:
    """``  key=default  help`` for each field of ``config_cls`` (those in ``names`` if given)."""
    rows = []
    for f in fields(config_cls):
        if names is not None and f.name not in names:
            continue
        default = _default(f)
        if is_dataclass(default):
            shown = f"{f.name}.<key>=..."
        elif isinstance(default, dict) and not default:
            shown = f"{f.name}.<key>=..."
        else:
            shown = f"{f.name}={override_value(default)}"
        rows.append((shown, option_help(f)))
    width = min(34, max(len(s) for s, _ in rows))
    return [f"  {s:<{width}s}  {h}" if len(s) <= width else f"  {s}\n  {'':<{width}s}  {h}"
            for s, h in rows]


def command_help(name: str, summary: str) -> str:
    """The help page of ``zsrl <name>``."""
    from zsrl_bench.cli.schemas import SCHEMAS, SWEEP_FIELDS

    if name not in SCHEMAS:
        return f"usage: zsrl {name}\n\n{summary}; it takes no options."
    schema = SCHEMAS[name]
    flags = "[-m] [--cfg job]" if name == "train" else "[--cfg job]"
    if schema.positional:
        flags = f"[<{schema.positional}>] {flags}"
    out = [f"usage: zsrl {name} {flags} [key=value ...]", "", f"{summary}.", "",
           "options (default):"]
    all_names = [f.name for f in fields(schema.config_cls)]
    sweep = [n for n in all_names if name == "train" and n in SWEEP_FIELDS]
    out += option_lines(schema.config_cls, [n for n in all_names if n not in sweep])
    if sweep:
        out += ["", "sweep options (with -m: zsrl train -m algorithm=fb,vcfb seed=range(0,3)):"]
        out += option_lines(schema.config_cls, sweep)
    if name == "train":
        out += ["", "config group algorithm: one option per registered method (`zsrl algorithms`)"
                "; `zsrl train algorithm=<name> domain=<d> dataset=<ds> --cfg job` prints every "
                "agent.* option with the values that run would use."]
    out += ["", "Hydra's override grammar: key=value, +key=value (add), ~key (remove), "
            "++key=value (add or set), lists [a,b], ${key} interpolation."]
    return "\n".join(out)
