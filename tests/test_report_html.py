"""report.html: one self-contained page holding every CSV table, every figure and provenance."""

from __future__ import annotations

import base64
import csv
import json
import math
from collections import Counter
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from analysis.report import build_report
from analysis.scores import PROTOCOL_TITLES, PROTOCOLS
from tests.synthetic_runs import write_run
from zsrl_bench.cli import grid_commands
from zsrl_bench.launch.grid import GridSpec

COMMIT = "0123456789abcdef0123456789abcdef01234567"
DIFF = "ab" * 32
PACKAGES = {"python": "3.11.7", "numpy": "2.3.5", "torch": "2.5.1+cpu"}
PNG = b"\x89PNG\r\n\x1a\n"
GRID = "tiny <&> grid"  # escaped on the page


class Page(HTMLParser):
    """Tables by id (caption, data-protocol, rows of cell texts), img sources, every src/href,
    the tags used and the text under each <h2 id=...>."""

    def __init__(self, text: str):
        super().__init__()
        self.tables: dict[str, dict[str, Any]] = {}
        self.images: list[str] = []
        self.links: list[str] = []
        self.tags: set[str] = set()
        self.text: dict[str | None, list[str]] = {}
        self.h1: list[str] = []
        self._section: str | None = None
        self._table: dict[str, Any] | None = None
        self._row: list[str] | None = None
        self._buffer: list[str] | None = None
        self._in_h1 = False
        self.feed(text)

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        self.tags.add(tag)
        self.links += [v for k, v in attrs if k in ("src", "href") and v is not None]
        if tag == "h1":
            self._in_h1 = True
        elif tag == "h2":
            self._section = a.get("id")
        elif tag == "table":
            self._table = {"caption": "", "protocol": a.get("data-protocol"), "rows": []}
            self.tables[str(a.get("id"))] = self._table
        elif tag == "tr":
            self._row = []
        elif tag in ("td", "th", "caption"):
            self._buffer = []
        elif tag == "img":
            self.images.append(str(a.get("src")))

    def handle_endtag(self, tag: str) -> None:
        if tag == "h1":
            self._in_h1 = False
        elif tag in ("td", "th") and self._row is not None and self._buffer is not None:
            self._row.append("".join(self._buffer))
            self._buffer = None
        elif tag == "caption" and self._table is not None and self._buffer is not None:
            self._table["caption"] = "".join(self._buffer)
            self._buffer = None
        elif tag == "tr" and self._table is not None and self._row is not None:
            self._table["rows"].append(self._row)
            self._row = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data: str) -> None:
        if self._buffer is not None:
            self._buffer.append(data)
        if self._in_h1:
            self.h1.append(data)
        self.text.setdefault(self._section, []).append(data)

    def section(self, name: str) -> str:
        return "".join(self.text.get(name, []))


def _grid(root: Path) -> None:
    """FB and BREEZE on walker and jaco, 2 seeds; BREEZE with another learning rate; meta.json
    with a dirty commit and package versions."""
    for method in ("fb", "breeze"):
        overrides = {"algorithm.lr": 3e-4} if method == "breeze" else None
        for domain in ("walker", "jaco"):
            for seed in (0, 1):
                write_run(root, method, domain, "rnd", seed, [10, 20, 30], episodes=4,
                          config_overrides=overrides)
    for path in (root / "runs").rglob("meta.json"):
        meta = json.loads(path.read_text())
        meta.update(git_commit=f"{COMMIT}-dirty", git_diff_sha256=DIFF, packages=PACKAGES,
                    dataset_id="d4t4s3t1d")
        path.write_text(json.dumps(meta))


def _cell(mean: float, std: float) -> str:
    return f"{mean:.0f}" if math.isnan(std) else f"{mean:.0f} ± {std:.0f}"


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Page, str]:
    root = tmp_path_factory.mktemp("results")
    _grid(root)
    result = build_report(root, GRID, out_dir=root / "reports" / "tiny", reps=50,
                          progress=False)
    text = result["html"].read_text()
    return result, Page(text), text


def test_report_html_is_written_and_returned(built: tuple[dict[str, Any], Page, str]) -> None:
    result, page, text = built
    out = result["out_dir"]
    assert result["html"] == out / "report.html" and result["html"] in result["files"]
    assert not list(out.glob(".report.html.*"))  # the temp file was renamed
    title = "".join(page.h1)
    assert title == f"zsrl-bench report: grid {GRID}" and "tiny &lt;&amp;&gt; grid" in text
    summary = page.section(None)
    assert "ExORL rnd (walker, jaco; 10,000 transitions per run)" in summary
    assert "full datasets" not in text  # 10 synthetic episodes are not the paper's datasets


def test_every_csv_table_is_on_the_page(built: tuple[dict[str, Any], Page, str]) -> None:
    result, page, _ = built
    paths = sorted((result["out_dir"] / "tables").glob("*.csv"))
    assert len(paths) == 8  # domains/tasks x best/last, aggregate, profiles, poi, comparison
    for path in paths:
        with path.open(newline="") as handle:
            rows = list(csv.reader(handle))
        table = page.tables[f"csv-{path.stem}"]
        assert table["rows"] == rows, path.name
        assert "best" in table["caption"] or "last" in table["caption"], path.name


def test_paper_tables_match_their_csv(built: tuple[dict[str, Any], Page, str]) -> None:
    result, page, _ = built
    for kind, labels in (("domains", 2), ("tasks", 3)):
        for protocol in PROTOCOLS:
            name = f"{kind}_full_{protocol}"
            table = page.tables[name]
            assert table["protocol"] == protocol
            assert PROTOCOL_TITLES[protocol] in table["caption"]
            assert table["rows"][0][labels:] == ["FB", "BREEZE"]
            shown = [c.rstrip("†") for row in table["rows"][1:] for c in row[labels:]]
            frame = pd.read_csv(result["out_dir"] / "tables" / f"{name}.csv")
            expected = [_cell(m, s) for m, s in zip(frame["mean"], frame["std"], strict=True)]
            assert Counter(shown) == Counter(expected), name
    aggregate = pd.read_csv(result["out_dir"] / "tables" / "aggregate_iqm_full.csv")
    rows = {r[0]: r for r in page.tables["aggregate_iqm_full"]["rows"][1:]}
    for r in aggregate.itertuples():
        column = 1 + PROTOCOLS.index(r.protocol)
        text = rows[{"fb": "FB", "breeze": "BREEZE"}[r.method]][column]
        assert text == f"{r.iqm:.3f} [{r.ci_low:.3f}, {r.ci_high:.3f}]"


def test_every_figure_is_embedded(built: tuple[dict[str, Any], Page, str]) -> None:
    result, page, _ = built
    files = sorted((result["out_dir"] / "figures").glob("*.png"))
    assert len(files) == 7  # aggregate, profiles, poi; curves and values per domain
    prefix = "data:image/png;base64,"
    assert len(page.images) == len(files) and all(s.startswith(prefix) for s in page.images)
    embedded = [base64.b64decode(s[len(prefix):], validate=True) for s in page.images]
    assert all(b.startswith(PNG) for b in embedded)
    assert Counter(embedded) == Counter(f.read_bytes() for f in files)


def test_page_opens_offline(built: tuple[dict[str, Any], Page, str]) -> None:
    _, page, text = built
    assert not [link for link in page.links if link.startswith(("http://", "https://", "//"))]
    assert all(link.startswith(("data:image/png;base64,", "#")) for link in page.links)
    assert not page.tags & {"script", "link", "iframe", "object", "embed"}
    assert "url(" not in text and "@import" not in text


def test_protocol_and_provenance(built: tuple[dict[str, Any], Page, str]) -> None:
    _, page, _ = built
    protocol = page.section("protocol")
    assert "best evaluation during training" in protocol and "last evaluation" in protocol
    assert "Evaluation episodes per task and evaluation: 4." in protocol
    assert "trim_mean(x, 0.25)" in protocol and "Walker 1000, Jaco 250" in protocol
    provenance = page.section("provenance")
    assert COMMIT in provenance and "Built " in provenance
    assert page.tables["git"]["rows"][1:] == [[COMMIT, "yes", DIFF, "8"]]
    assert page.tables["packages"]["rows"][1:] == [[k, v] for k, v in PACKAGES.items()]
    datasets = page.tables["datasets"]["rows"][1:]
    assert {tuple(r[:5]) for r in datasets} == {("exorl", "rnd", d, "full", "d4t4s3t1d")
                                                for d in ("walker", "jaco")}
    assert page.tables["runs-per-cell"]["rows"][1] == ["full", "exorl", "rnd", "walker",
                                                       "2 (seeds 0, 1)", "2 (seeds 0, 1)"]
    differences = page.tables["config-differences"]["rows"]
    assert differences == [["Key", "FB", "BREEZE"], ["algorithm.lr", "0.0001", "0.0003"]]


def test_zsrl_report_prints_the_page(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                     capsys: pytest.CaptureFixture) -> None:
    import analysis.report

    out = tmp_path / "reports" / "g"
    monkeypatch.setattr(grid_commands, "_grid_cells", lambda cfg: (GridSpec(name="g"), [], []))
    monkeypatch.setattr(analysis.report, "build_report", lambda *a, **k: {
        "out_dir": out, "report": out / "report.md", "html": out / "report.html"})
    grid_commands.run_report(grid_commands.ReportConfig(grid="g", results_root=str(tmp_path)))
    assert capsys.readouterr().out.splitlines() == [f"report of grid g: {out}",
                                                    f"one-page report: {out / 'report.html'}"]


def test_report_md_and_html_state_one_protocol(built: tuple[dict[str, Any], Page, str]) -> None:
    """Both writers print analysis/protocol_text.py's statements, computed once."""
    from analysis.protocol_text import protocol_items

    result, page, _ = built
    data = result["data"]
    items = protocol_items(data.max_returns, data.episodes, data.reps, data.curve_reps,
                           data.seed, data.tasks_by_domain)
    assert any(i.text.startswith("Tasks in the numbers: ") for i in items)
    markdown = result["report"].read_text()
    protocol = page.section("protocol")
    for item in items:
        assert item.text in markdown and item.text in protocol, item.text
