"""Grids that run the same cells differently keep their runs apart: no run folder of one is the
other's, so neither refuses nor moves aside the other's runs."""

from __future__ import annotations

import pytest

from zsrl_bench import cli


def _folders(capsys: pytest.CaptureFixture, grid: str) -> set[str]:
    assert cli.main(["grid", f"grid={grid}", "dry_run=true", "results_root=/r"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    folders = {line.split("  # ", 1)[1] for line in lines}
    assert len(folders) == len(lines)  # one folder per cell
    return folders


@pytest.mark.parametrize(("first", "second"), [
    ("zero_shot_rl_full", "paper_full"), ("zero_shot_rl_100k", "paper_100k"),
    ("zero_shot_rl_full", "zero_shot_rl_full_replication"),
    ("zero_shot_rl_100k", "zero_shot_rl_100k_replication"),
    ("paper_full", "paper_full_replication"), ("paper_100k", "paper_100k_replication"),
    ("paper_full", "paper_full_replayed")])
def test_dry_runs_list_no_run_folder_in_common(capsys: pytest.CaptureFixture, first: str,
                                               second: str) -> None:
    ours, theirs = _folders(capsys, first), _folders(capsys, second)
    assert ours and theirs and not ours & theirs
    # the same cell of both lives under one method folder, a level apart
    if first.startswith("zero_shot_rl") and second.startswith("paper"):
        assert any("/fb/zero_shot_rl/" in f for f in ours)


def test_the_replayed_grid_is_paper_full_on_the_replayed_source() -> None:
    from zsrl_bench.launch.grid import load_grid

    plain, replayed = load_grid("paper_full"), load_grid("paper_full_replayed")
    assert replayed.source == "exorl_replayed" and plain.source == "exorl"
    for key in ("methods", "domains", "datasets", "seeds", "subsample", "train", "method_train"):
        assert getattr(replayed, key) == getattr(plain, key), key
