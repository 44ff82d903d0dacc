"""The reference launchers' effective values, derived from the method pages' tables.

Each page's "The launcher's effective values" table records, per reference key, the agent yaml's
value, the launcher's argparse default and the point_mass_maze branch's value. This test applies
the launchers' own order to them (yaml, then ``config.update(vars(args))``, then the maze
branch; ``--lagrange``'s string made a bool as the launcher does) and checks what
``zsrl train ... --cfg job`` composes, so a default that drifts from its page fails here.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from zsrl_bench.cli.app import main

DOCS = Path(__file__).resolve().parents[1] / "docs" / "methods"
SECTION = "## The launcher's effective values"
MISSING = "—"
METHODS = ("cql", "td3", "fb", "vcfb", "mcfb", "sf_lap", "breeze")


def page_rows(method: str) -> list[list[str]]:
    """The section's table rows as cells: key, yaml, argparse, maze branch, option."""
    text = (DOCS / f"{method}.md").read_text()
    assert SECTION in text, f"docs/methods/{method}.md has no {SECTION!r} section"
    section = text.split(SECTION, 1)[1].split("\n## ", 1)[0]
    rows = [[c.strip() for c in line.strip().strip("|").split("|")]
            for line in section.splitlines() if line.startswith("| `")]
    assert rows, f"docs/methods/{method}.md: the section has no table rows"
    return rows


def cell_value(cell: str) -> object:
    """A cell's value (its first token): ``—`` none, ``"..."`` a string, else YAML."""
    token = cell.split(" (", 1)[0].strip()
    if token == MISSING:
        return MISSING
    if token.startswith('"'):
        return token.strip('"')
    return yaml.safe_load(token)


def launcher_effective(rows: list[list[str]], domain: str) -> dict[str, object]:
    """Option -> value as the launcher builds its config for ``domain``."""
    out: dict[str, object] = {}
    for key, yaml_cell, argparse_cell, maze_cell, option_cell in rows:
        value = cell_value(yaml_cell)
        argparse_value = cell_value(argparse_cell)
        if argparse_value is not MISSING:  # config.update(vars(args))
            value = argparse_value
            if key.strip("`") == "lagrange":  # `if args.lagrange == "True": ... = True` ...
                value = {"True": True, "False": False}.get(value, value)
        if domain == "point_mass_maze" and cell_value(maze_cell) is not MISSING:
            value = cell_value(maze_cell)
        assert value is not MISSING, f"{key}: no value in any column"
        out[option_cell.strip("`")] = value
    return out


def composed_agent(capsys, method: str, domain: str) -> dict:
    capsys.readouterr()
    assert main(["train", f"algorithm={method}", f"domain={domain}", "dataset=rnd",
                 "--cfg", "job"]) == 0
    return yaml.safe_load(capsys.readouterr().out)["agent"]


@pytest.mark.parametrize("domain", ["walker", "point_mass_maze"])
@pytest.mark.parametrize("method", METHODS)
def test_defaults_are_the_launchers_effective_values(capsys, method: str, domain: str) -> None:
    expected = launcher_effective(page_rows(method), domain)
    agent = composed_agent(capsys, method, domain)
    for option, value in expected.items():
        assert option in agent, f"{method}: the page names option {option!r}, not a field"
        assert agent[option] == value, (method, domain, option, agent[option], value)


def test_the_derivation_reads_the_argparse_over_the_yaml() -> None:
    """Negative control: the CQL rows give what the launcher ran, not the yaml's values."""
    rows = page_rows("cql")
    yaml_only = {r[4].strip("`"): cell_value(r[1]) for r in rows}
    effective = launcher_effective(rows, "walker")
    assert yaml_only["gamma"] == 0.99 and yaml_only["cql_lagrange"] is False
    assert effective["gamma"] == 0.98 and effective["cql_lagrange"] is True


def test_the_documented_commands_show_the_issue_values(capsys) -> None:
    cql = composed_agent(capsys, "cql", "walker")
    assert (cql["gamma"], cql["cql_lagrange"]) == (0.98, True)
    for method in ("fb", "vcfb", "mcfb", "sf_lap"):
        agent = composed_agent(capsys, method, "point_mass_maze")
        assert (agent["gamma"], agent["z_dim"]) == (0.99, 100), method
        agent = composed_agent(capsys, method, "walker")
        assert (agent["gamma"], agent["z_dim"]) == (0.98, 50), method
    hilp = composed_agent(capsys, "hilp", "point_mass_maze")
    assert hilp["z_dim"] == 50  # HILP's runs came from its own code, not these launchers
