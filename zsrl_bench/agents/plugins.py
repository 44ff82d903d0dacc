"""Where the method plug-ins live and which names they declare, read without importing them.

A method registers itself with ``@register("<name>", ...)`` in a module of the ``algorithms``
package. Importing the plug-ins imports torch, which ``zsrl status`` and ``zsrl report`` do not
need; so the declared names are read from the source (each ``register`` call's literal first
argument), as Airflow's safe mode scans DAG files before importing them. The registry checks,
once it does import them, that every plug-in name was declared this way.
"""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

PLUGIN_PACKAGE = "algorithms"  # where methods live; found by name, as entry points are


def plugin_folder() -> Path | None:
    """The folder of the plug-in package (None when it cannot be found), located, not imported."""
    spec = importlib.util.find_spec(PLUGIN_PACKAGE)
    locations = list(spec.submodule_search_locations or []) if spec else []
    return Path(locations[0]) if locations else None


def names_in_source(source: str) -> list[str]:
    """The literal names of the ``register("<name>", ...)`` calls in one module's source."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Call) or not node.args:
            continue
        func = node.func
        called = func.id if isinstance(func, ast.Name) else getattr(func, "attr", None)
        first = node.args[0]
        if called == "register" and isinstance(first, ast.Constant) and isinstance(first.value,
                                                                                   str):
            found.append(first.value)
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
