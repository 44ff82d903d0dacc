"""`zsrl report` on hostile records (issue 38, cases 4 and 6): a non-finite return is refused
where it is read, naming file and line, before anything is written; runs of different
evaluation protocols are reported with the note that says so."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from analysis.report import build_report
from tests.synthetic_runs import write_run
from zsrl_bench.core.errors import UserError


def _runs(root: Path) -> list[Path]:
    return [write_run(root, "fb", "walker", "rnd", seed, [100, 200]) for seed in (0, 1)]


@pytest.mark.parametrize("value", ["inf", "nan", "-inf"])
def test_a_non_finite_return_is_refused_naming_file_and_line(tmp_path: Path, value: str) -> None:
    run = _runs(tmp_path)[1]
    eval_csv = run / "eval.csv"
    lines = eval_csv.read_text().splitlines()
    step, task, episode, _ = lines[3].split(",")
    lines[3] = ",".join([step, task, episode, value])
    eval_csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(UserError) as caught:
        build_report(tmp_path, "g", reps=10, progress=False)
    message = str(caught.value)
    assert f"{eval_csv}, line 4" in message and "not a finite number" in message
    assert "\n" not in message
    assert not (tmp_path / "reports").exists()  # refused before writing anything


def test_mixed_protocols_get_the_note(tmp_path: Path, capsys) -> None:
    for run, protocol in zip(_runs(tmp_path), (1, 2), strict=True):
        meta = json.loads((run / "meta.json").read_text())
        meta["protocol"] = protocol
        (run / "meta.json").write_text(json.dumps(meta))
    out = build_report(tmp_path, "g", reps=10, progress=True)
    assert "different evaluation protocols (1, 2" in capsys.readouterr().err
    assert "different evaluation protocol versions (1, 2" in out["report"].read_text()
    assert list(out["runs"]["protocol"].astype("Int64")) in ([1, 2], [2, 1])
