"""Every `zsrl ...` command printed in README.md and docs/*.md composes as printed: its command,
flags and options exist and parse (run with --cfg job, which prints the config and runs
nothing), so the docs cannot drift from the command line."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from zsrl_bench.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def doc_commands() -> list[tuple[str, str]]:
    """(page, command line) of every line starting with `zsrl ` in a ```bash block."""
    found = []
    for page in PAGES:
        for block in re.findall(r"```bash\n(.*?)```", page.read_text(), re.S):
            for line in block.splitlines():
                line = line.split("  #")[0].strip()
                if line.startswith("zsrl ") and "--shell-completion" not in line:
                    found.append((page.name, line))
    return found


COMMANDS = doc_commands()


def test_the_docs_print_commands() -> None:
    assert {page for page, _ in COMMANDS} >= {"README.md", "cli.md", "replication.md"}


@pytest.mark.parametrize(("page", "line"), COMMANDS, ids=[f"{p}:{i}" for i, (p, _) in
                                                          enumerate(COMMANDS)])
def test_doc_command_composes(capsys, page: str, line: str) -> None:
    words = shlex.split(line)[1:]
    if words[0] in ("algorithms",):  # takes no options and runs instantly
        assert main(words) == 0
        return
    code = main([*words, "--cfg", "job"])
    err = capsys.readouterr().err
    assert code == 0, f"{page}: {line}: {err}"


SCRIPTS = sorted(p for p in (ROOT / "benchmarks").glob("*.py") if not p.name.startswith("_"))


@pytest.mark.parametrize("script", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_benchmark_scripts_answer_help_and_refuse_bad_options_in_one_line(script: Path) -> None:
    import subprocess
    import sys

    shown = subprocess.run([sys.executable, str(script), "--help"], capture_output=True,
                           text=True, timeout=120)
    assert shown.returncode == 0, shown.stderr
    assert "usage" in shown.stdout.lower() or "python benchmarks/" in shown.stdout
    bad = subprocess.run([sys.executable, str(script), "--no-such-option", "nope=1"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) <= 2, bad.stderr


def test_licence_citation_and_changelog_are_in_place() -> None:
    import tomllib

    import yaml

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == "MIT" and (ROOT / "LICENSE").read_text().startswith("MIT")
    citation = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    titles = " | ".join(ref["title"] for ref in citation["references"])
    for paper in ("Towards Robust Zero-Shot", "Low Quality Data", "Hilbert Representations",
                  "Change the Data"):
        assert paper in titles
    assert "## Unreleased" in (ROOT / "CHANGELOG.md").read_text()
