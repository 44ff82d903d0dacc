"""The floor plan holds: every module sits in a layer, imports only flow down, no import cycles.

Layers, top to bottom (a module may import its own layer and any layer below it):
cli > launch > training > algorithms > agents, explore > data, analysis > envs, nets > records >
core. ``analysis`` reads run records only (core, records, and envs for a domain's best return).
Plug-ins (``algorithms``, ``zsrl_bench.explore``) are found by name at run time, as entry points
would be, so the registries below them do not import them.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RANK = {"core": 0, "records": 1, "envs": 2, "nets": 2, "data": 3, "analysis": 3, "agents": 4,
        "explore": 4, "algorithms": 5, "training": 6, "launch": 7, "cli": 8}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if parts[0] == "zsrl_bench" and len(parts) > 1 else parts[0]


def project_modules() -> dict[str, Path]:
    paths = [p for top in ("zsrl_bench", "algorithms", "analysis")
             for p in (ROOT / top).rglob("*.py")]
    return {module_name(p): p for p in paths}


def imports_of(path: Path, modules: dict[str, Path]) -> set[str]:
    """Project modules that ``path`` imports anywhere (functions included)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        for name in names:
            while name and name not in modules:
                name = name.rpartition(".")[0]
            if name:
                found.add(name)
    return found


def graph() -> dict[str, set[str]]:
    modules = project_modules()
    return {m: imports_of(p, modules) - {m} for m, p in modules.items()}


def test_every_zsrl_bench_module_sits_in_a_layer_folder():
    loose = [p.name for p in (ROOT / "zsrl_bench").glob("*.py") if p.name != "__init__.py"]
    assert loose == []
    folders = {p.name for p in (ROOT / "zsrl_bench").iterdir()
               if p.is_dir() and (p / "__init__.py").is_file()}
    assert folders <= set(RANK), folders - set(RANK)


def test_imports_flow_down_the_layers():
    upward = []
    for module, targets in graph().items():
        if module == "zsrl_bench":
            continue
        for target in targets:
            if target == "zsrl_bench" or layer(target) == layer(module):
                continue
            if RANK[layer(target)] >= RANK[layer(module)]:
                upward.append(f"{module} -> {target}")
    assert upward == []


def test_no_import_cycles():
    edges = graph()
    state: dict[str, int] = {}  # 1: on the stack, 2: done
    cycles = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                cycles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt, [*stack, nxt])
        state[node] = 2

    for node in sorted(edges):
        if node not in state:
            visit(node, [node])
    assert cycles == []


def test_analysis_imports_no_torch():
    code = "import sys, analysis.store, analysis.report; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, check=True)
    assert out.stdout.strip() == "False"
