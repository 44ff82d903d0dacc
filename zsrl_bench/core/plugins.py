"""Where the method plug-ins live and which names they declare, read without importing them.

A method registers itself with ``@register("<name>", ...)`` in a module of the ``algorithms``
package. Importing the plug-ins imports torch, which ``zsrl status`` and ``zsrl report`` do not
need; so the declared names are read from the source (each ``register`` call's literal first
argument), as Airflow's safe mode scans DAG files before importing them. The registry checks,
once it does import them, that every plug-in name was declared this way. A method's
``legacy_train={...}`` (a literal dict: how records written before a train option existed
behaved for it) is read the same way, for the readers of old records.
"""

from __future__ import annotations

import ast
import functools
import importlib.util
from pathlib import Path
from typing import Any

from zsrl_bench.core.errors import UserError

PLUGIN_PACKAGE = "algorithms"  # where methods live; found by name, as entry points are


def plugin_folder() -> Path | None:
    """The folder of the plug-in package (None when it cannot be found), located, not imported."""
    spec = importlib.util.find_spec(PLUGIN_PACKAGE)
    locations = list(spec.submodule_search_locations or []) if spec else []
    return Path(locations[0]) if locations else None


def _register_calls(source: str) -> list[ast.Call]:
    """The ``register("<name>", ...)`` calls of one module's source with a literal name."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Call) or not node.args:
            continue
        func = node.func
        called = func.id if isinstance(func, ast.Name) else getattr(func, "attr", None)
        first = node.args[0]
        if called == "register" and isinstance(first, ast.Constant) and isinstance(first.value,
                                                                                   str):
            found.append(node)
    return found


def names_in_source(source: str) -> list[str]:
    """The literal names of the ``register("<name>", ...)`` calls in one module's source."""
    return [call.args[0].value for call in _register_calls(source)]  # type: ignore[attr-defined]


def legacy_in_source(source: str, where: str = "<source>") -> dict[str, dict[str, Any]]:
    """``{name: legacy_train}`` of the register calls that pass ``legacy_train=`` (a literal
    dict, or None); anything else is one line naming ``where`` and the method."""
    found: dict[str, dict[str, Any]] = {}
    for call in _register_calls(source):
        name = call.args[0].value  # type: ignore[attr-defined]
        for keyword in call.keywords:
            if keyword.arg != "legacy_train":
                continue
            try:
                value = ast.literal_eval(keyword.value)
            except (ValueError, TypeError, SyntaxError):
                value = ...
            if value is not None and not isinstance(value, dict):
                raise UserError(f"{where}: @register({name!r}, ...) legacy_train= must be a "
                                f"literal dict (or None), so that readers of old records find "
                                f"it without importing the methods")
            if value:
                found[name] = value
    return found


def declared_names() -> dict[str, str]:
    """``{name: module}`` for every method the plug-in package declares (read, not imported)."""
    folder = plugin_folder()
    if folder is None:
        return {}
    declared: dict[str, str] = {}
    for path in sorted(folder.rglob("*.py")):
        module = ".".join((PLUGIN_PACKAGE, *path.relative_to(folder).with_suffix("").parts))
        for name in names_in_source(path.read_text(encoding="utf-8")):
            declared[name] = module.removesuffix(".__init__")
    return declared


@functools.cache
def declared_legacy_train() -> dict[str, dict[str, Any]]:
    """``{name: {train option: value}}``: how each plug-in's records written before an option
    existed behaved (read from the source, not imported; the registry checks it matches)."""
    folder = plugin_folder()
    if folder is None:
        return {}
    found: dict[str, dict[str, Any]] = {}
    for path in sorted(folder.rglob("*.py")):
        found.update(legacy_in_source(path.read_text(encoding="utf-8"), str(path)))
    return found
