"""Tables, figures and the report from synthetic run records."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis import figures, scores, tables
from analysis.report import build_report
from analysis.store import load_store, read_diagnostics
from tests.synthetic_runs import write_grid, write_run
from tests.test_scores import hand_grid
from zsrl_bench.core.errors import UserError


@pytest.fixture
def hand_cells(tmp_path: Path) -> pd.DataFrame:
    hand_grid(tmp_path)
    store = load_store(tmp_path)
    return scores.cell_results(scores.task_scores(store.returns), store.runs)


def test_domain_table_by_hand(hand_cells: pd.DataFrame) -> None:
    # best: fb 225 ± 106 (step 10) beats breeze 200 ± 71; last: fb 175 ± 35 loses to breeze
    best = tables.table_frame(hand_cells, "full", "best").set_index("method")
    assert best.loc["fb", "text"] == "225 ± 106" and best.loc["fb", "best"]
    assert best.loc["breeze", "text"] == "200 ± 71" and not best.loc["breeze", "best"]
    last = tables.table_frame(hand_cells, "full", "last").set_index("method")
    assert last.loc["fb", "text"] == "175 ± 35" and not last.loc["fb", "best"]
    assert last.loc["breeze", "best"]
    md = tables.to_markdown(tables.table_frame(hand_cells, "full", "best"), "full", "best")
    assert "| Dataset | Domain | FB | BREEZE |" in md  # the paper's column order
    assert "| RND | Walker | **225 ± 106** | 200 ± 71 |" in md
    assert "Table 1 layout" in md and "best evaluation during training" in md
    tex = tables.to_latex(tables.table_frame(hand_cells, "full", "last"), "full", "last")
    assert r"175 $\pm$ 35 & \textbf{200 $\pm$ 71} \\" in tex and "last evaluation" in tex


def test_task_table_and_csv(hand_cells: pd.DataFrame) -> None:
    frame = tables.table_frame(hand_cells, "full", "best", per_task=True)
    md = tables.to_markdown(frame, "full", "best", per_task=True)
    rows = [line for line in md.splitlines() if line.startswith("| ") and "---" not in line]
    assert rows[0] == "| Dataset | Domain | Task | FB | BREEZE |"
    # the paper's task order (walk before stand), the domain score last
    assert [r.split(" | ")[2] for r in rows[1:]] == ["walk", "stand", "whole performance"]
    assert "**300 ± 141**" in rows[1]  # fb walk at fb's step 10; breeze stand at its step 20:
    assert rows[2] == "|  |  | stand | 150 ± 71 | **200 ± 71** |"
    csv = pd.read_csv(pd.io.common.StringIO(tables.to_csv(frame)))
    fb_stand = csv[(csv["method"] == "fb") & (csv["task"] == "stand")].iloc[0]
    assert fb_stand["mean"] == pytest.approx(150) and fb_stand["step"] == 10


def test_unfinished_cells_are_flagged(tmp_path: Path) -> None:
    write_run(tmp_path, "fb", "walker", "rnd", 0, [10], np.array([100.0]), tasks=["stand"])
    write_run(tmp_path, "fb", "walker", "rnd", 1, [10], np.array([300.0]), tasks=["stand"],
              status="running", steps=50)
    write_run(tmp_path, "breeze", "walker", "rnd", 0, [10], np.array([50.0]), tasks=["stand"])
    store = load_store(tmp_path)
    cells = scores.cell_results(scores.task_scores(store.returns), store.runs)
    md = tables.to_markdown(tables.table_frame(cells, "full", "best"), "full", "best")
    assert "| **200 ± 141**† | 50† |" in md  # one seed: no ±; both flagged
    assert "FB rnd/walker: 2 seeds at step 10, 1/2 runs finished" in md
    assert "BREEZE rnd/walker: 1 seed at step 10, 1/1 runs finished" in md


def test_paper_comparison(tmp_path: Path) -> None:
    write_run(tmp_path, "fb", "walker", "rnd", 0, [10], np.array([[900.0, 800, 350, 550]]))
    write_run(tmp_path, "fb", "walker", "random", 0, [10], source="local")  # not in the paper
    store = load_store(tmp_path)
    cells = scores.cell_results(scores.task_scores(store.returns), store.runs)
    comparison = tables.paper_comparison(cells).set_index("task")
    assert len(comparison) == 5  # 4 tasks + the domain score
    whole = comparison.loc["whole_performance"]
    assert (whole["paper_mean"], whole["paper_std"]) == (661, 10)  # Table 1, FB, RND walker
    assert whole["ours_mean"] == pytest.approx(650) and whole["diff"] == pytest.approx(-11)
    assert comparison.loc["walk", "paper_mean"] == 918


def test_figure_data(tmp_path: Path) -> None:
    hand_grid(tmp_path)
    write_run(tmp_path, "fb", "walker", "aps", 0, [10, 20], tasks=["stand"], diagnostics="all")
    store = load_store(tmp_path)
    curves = scores.learning_curves(scores.task_scores(store.returns))
    drawn = figures.plot_learning_curves(curves, "full", "walker", tmp_path / "curves")
    assert (tmp_path / "curves.png").is_file() and (tmp_path / "curves.pdf").is_file()
    fb = drawn[(drawn["method"] == "fb") & (drawn["dataset"] == "rnd")].set_index("step")
    assert fb.loc[10, "mean"] == pytest.approx(225) and fb.loc[20, "mean"] == pytest.approx(175)
    assert set(drawn["dataset"]) == {"rnd", "aps"}

    samples = read_diagnostics(store.runs)
    pooled = figures.plot_value_distributions(samples, "full", "walker", tmp_path / "values")
    expected = []
    for run in sorted(store.runs["path"]):
        if "/fb/" in run and "exorl-rnd" in run:
            with np.load(Path(run) / "diagnostics" / "step_20.npz") as npz:
                expected += [npz[k] for k in npz.files if k.endswith("/M")]
    got = pooled[(pooled["method"] == "fb") & (pooled["dataset"] == "rnd")
                 & (pooled["kind"] == "M")]["value"].to_numpy()
    np.testing.assert_allclose(np.sort(got), np.sort(np.concatenate(expected)), rtol=1e-6)
    assert set(pooled["method"]) == {"fb", "breeze"} and set(pooled["kind"]) == {"M", "Q"}


def _links(report: Path) -> list[str]:
    return re.findall(r"\]\(([^)]+)\)", report.read_text())


def test_report_writes_every_file(tmp_path: Path) -> None:
    write_grid(tmp_path, ["fb", "breeze"], ["walker", "jaco"], ["rnd"], [0, 1], [10, 20, 30],
               episodes=4)
    write_run(tmp_path, "fb", "walker", "aps", 0, [10], status="failed", tasks=["stand"])
    cells = [(m, d, "rnd", "full", s) for m in ("fb", "breeze") for d in ("walker", "jaco")
             for s in (0, 1, 2)]
    result = build_report(tmp_path, "tiny", cells=cells + [("fb", "walker", "aps", "full", 0)],
                          reps=100, progress=False)
    out = tmp_path / "reports" / "tiny"
    assert result["out_dir"] == out and result["report"] == out / "report.md"
    names = {p.relative_to(out).as_posix() for p in result["files"]}
    for stem in ("tables/domains_full_best", "tables/domains_full_last", "tables/tasks_full_best",
                 "tables/tasks_full_last", "tables/paper_comparison"):
        assert {f"{stem}.md", f"{stem}.tex", f"{stem}.csv"} <= names, stem
    for stem in ("aggregate_iqm_full", "profiles_full", "poi_full", "curves_full_walker",
                 "curves_full_jaco", "values_full_walker", "values_full_jaco"):
        assert {f"figures/{stem}.png", f"figures/{stem}.pdf"} <= names, stem
    assert {"store/returns.parquet", "store/returns.csv", "store/runs.csv",
            "report.md"} <= names
    assert all((out / link).is_file() for link in _links(out / "report.md"))
    text = (out / "report.md").read_text()
    assert "4 runs the grid defines have no run directory yet" in text  # seed 2 x 4 cells
    assert "Failed runs (left out of the numbers)" in text and "FloatingPointError" in text
    assert "aps" not in set(result["cells"]["dataset"])  # the failed run's cell has no numbers
    agg = result["aggregates"]["full"]["best"].set_index("method")
    assert agg.loc["fb", "runs"] == 2 and agg.loc["fb", "tasks"] == 8


def test_report_one_method_one_seed_one_dataset(tmp_path: Path) -> None:
    write_run(tmp_path, "fb", "walker", "rnd", 0, [10, 20], tasks=["stand"], diagnostics="none")
    out = tmp_path / "elsewhere"
    (out / "figures").mkdir(parents=True)
    (out / "figures" / "poi_full.png").write_bytes(b"left by an earlier build")
    result = build_report(tmp_path, "one", out_dir=out, reps=50, progress=False)
    assert (out / "report.md").is_file() and (out / "tables" / "domains_full_best.tex").is_file()
    assert (out / "figures" / "aggregate_iqm_full.png").is_file()
    assert not (out / "figures" / "poi_full.png").exists()  # needs two methods: stale, removed
    assert "No diagnostics" in (out / "report.md").read_text()
    assert result["aggregates"]["full"]["best"]["runs"].tolist() == [1]


def test_report_without_runs(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="no run directories"):
        build_report(tmp_path, "empty", progress=False)
    write_run(tmp_path, "fb", "walker", "rnd", 0, [10], tasks=["stand"], status="failed")
    with pytest.raises(UserError, match=r"none of the 1 runs .*\(1 failed; failed runs are left"):
        build_report(tmp_path, "failed", progress=False)



def test_scores_normalised_by_a_reference_method(tmp_path: Path) -> None:
    """zero-shot-rl's Figure 2: every method's per-task IQM over CQL's seed mean on the same
    task; the reference itself and tasks where it scores 0 are left out."""
    from rliable import metrics

    tasks = ["stand", "walk", "run", "flip"]
    level = {"cql": [400.0, 200.0, 100.0, 0.0], "fb": [200.0, 300.0, 50.0, 10.0],
             "sf_lap": [100.0, 100.0, 100.0, 5.0]}
    for method, values in level.items():
        for seed in (0, 1):
            write_run(tmp_path, method, "walker", "rnd", seed, [10],
                      lambda i, step, task, v=values, s=seed: [v[tasks.index(task)] + 20 * s] * 4)
    out = build_report(tmp_path, "ref", reps=200, progress=False, reference="cql")
    ratio = out["by_reference"]["full"]["matrices"]["best"]
    assert set(ratio.scores) == {"fb", "sf_lap"} and ratio.unscored == 0
    cql_mean = np.array([410.0, 210.0, 110.0, 10.0])  # seeds 0 and 1: +0 and +20
    fb = np.array([[200.0, 300.0, 50.0, 10.0], [220.0, 320.0, 70.0, 30.0]]) / cql_mean
    order = [tasks.index(task) for _, _, task in ratio.tasks]  # the matrix's columns are sorted
    fb = fb[:, order]
    np.testing.assert_allclose(ratio.scores["fb"], fb, rtol=1e-9)
    frame = out["by_reference"]["full"]["aggregates"]["best"].set_index("method")
    assert frame.loc["fb", "iqm"] == pytest.approx(metrics.aggregate_iqm(fb))
    for name in ("aggregate_iqm_full_vs_cql.csv", "profiles_full_vs_cql.csv"):
        assert (out["out_dir"] / "tables" / name).is_file()
    assert "aggregate_iqm_full_vs_cql" in out["figures"]
    text = out["report"].read_text()
    assert "### Normalised by CQL" in text and "aggregate_iqm_full_vs_cql" in text
    assert "Normalised by CQL (per task)" in out["html"].read_text()
    # a task where the reference scores 0 has no ratio
    zero = scores.reference_normalised(scores.Matrices(
        {"cql": np.array([[0.5, 0.0]]), "fb": np.array([[0.2, 0.3]])},
        [("walker", "rnd", "stand"), ("walker", "rnd", "walk")]), "cql")
    assert zero.unscored == 1 and zero.tasks == [("walker", "rnd", "stand")]
    np.testing.assert_allclose(zero.scores["fb"], [[0.4]])


def test_reference_step_rules_give_different_normalisers(tmp_path: Path) -> None:
    """zero-shot-rl keeps each CQL run's own best evaluation of its one task; the cell-step rule
    takes CQL's seed mean at the step its domain mean chooses. Here CQL's stand peaks at step 10
    and walk at step 20, and its domain mean picks step 10 (mean 350 > 300), so walk's normaliser
    is 400 by the first rule and 100 by the second."""
    tasks = ["stand", "walk"]
    cql = {10: {"stand": 600.0, "walk": 100.0}, 20: {"stand": 200.0, "walk": 400.0}}
    for seed in (0, 1):
        write_run(tmp_path, "cql", "walker", "rnd", seed, [10, 20], tasks=tasks,
                  returns=lambda i, step, task, s=seed: [cql[step][task] + 10 * s] * 4)
        write_run(tmp_path, "fb", "walker", "rnd", seed, [10, 20], tasks=tasks,
                  returns=lambda i, step, task: [300.0] * 4)
    fb = {}
    for rule in ("task_run_best", "cell_step"):
        out = build_report(tmp_path, "ref", out_dir=tmp_path / rule, reps=100, progress=False,
                           reference="cql", reference_step=rule)
        ratio = out["by_reference"]["full"]["matrices"]["best"]
        assert [t for _, _, t in ratio.tasks] == tasks
        fb[rule] = ratio.scores["fb"]
        text = out["report"].read_text()
        assert f"`reference_step={rule}`" in text
        assert f"reference_step={rule}" in out["html"].read_text()
    # seeds add 0 and 10: the normaliser is the mean of the two runs' scores
    np.testing.assert_allclose(fb["task_run_best"], np.full((2, 2), 300.0) / [605.0, 405.0])
    np.testing.assert_allclose(fb["cell_step"], np.full((2, 2), 300.0) / [605.0, 105.0])
    with pytest.raises(UserError, match="reference_step=median"):
        build_report(tmp_path, "ref", reps=10, progress=False, reference="cql",
                     reference_step="median")
