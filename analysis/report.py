"""``build_report``: the store, tables, rliable aggregates and figures of one grid, indexed by
``report.md`` under ``<results_root>/reports/<grid>/``, and all of it on one self-contained page,
``report.html`` (analysis/html_page.py).

Which runs count: every run found (or every run of ``cells``), using every evaluation it has
written, so a report mid-grid shows partial curves; tables flag cells with fewer seeds or with
runs not finished (†), and report.md lists each run's status. Failed runs are kept in the store
but left out of the numbers (listed with their error) unless ``include_failed=True``.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis import figures, html_page, like_for_like, scores, tables
from analysis.scores import PROTOCOLS
from analysis.store import (
    RUN_KEY,
    check_poolable,
    check_unique_runs,
    load_store,
    read_diagnostics,
    save_store,
)
from zsrl_bench.core.atomic import write_text
from zsrl_bench.core.errors import UserError
from zsrl_bench.records.runs import now

Cell = tuple[str, str, str, str, int]


class _Progress:
    def __init__(self, enabled: bool):
        self.enabled, self.start = enabled, time.perf_counter()

    def __call__(self, message: str) -> None:
        if self.enabled:
            print(f"[report {time.perf_counter() - self.start:6.1f}s] {message}", file=sys.stderr,
                  flush=True)


REFERENCE_TAUS = np.linspace(0.0, 2.0, 81)  # profiles w.r.t. a reference: 1 = its score


def _rel(path: Path, out: Path) -> str:
    return path.relative_to(out).as_posix()


def _links(out: Path, stem: Path, exts: Sequence[str]) -> str:
    return ", ".join(f"[{ext}]({_rel(stem.with_suffix('.' + ext), out)})" for ext in exts
                     if stem.with_suffix("." + ext).is_file())


def build_report(results_root: str | os.PathLike, grid_name: str,
                 out_dir: str | os.PathLike | None = None, cells: Collection[Cell] | None = None,
                 reps: int = 50_000, progress: bool = True, *, curve_reps: int | None = None,
                 seed: int = 0, include_failed: bool = False,
                 max_returns: dict[str, float] | None = None,
                 reference: str | None = None,
                 reference_step: str = "task_run_best") -> dict[str, Any]:
    """Write the report of the runs under ``<results_root>/runs/`` (see module doc).

    cells: the (method, domain, dataset, regime, seed) the grid defines; None = every run found.
    reps: bootstrap reps of the aggregate-IQM CIs; curve_reps (default min(reps, 2000), as
    rliable's examples) those of performance profiles and probability of improvement; seed fixes
    every bootstrap. max_returns: {domain: max return} for normalising (default: episode
    length, i.e. 1000 walker/quadruped, 250 jaco). reference: a method whose per-task scores
    the others are also normalised by (zero-shot-rl's Figure 2, w.r.t. single-task CQL):
    aggregates and profiles ``*_<regime>_vs_<reference>``; None: none. reference_step: how
    the reference's per-task score is chosen (``scores.REFERENCE_STEPS``: "task_run_best", each
    run's own best evaluation of the task, as zero-shot-rl; "cell_step", the protocol's step).
    Returns {"out_dir", "report" (report.md), "html" (report.html), "files", "runs", "cells",
    "curves", "aggregates", "profiles", "poi", "matrices", "figures", "missing", "timings"}.
    """
    if reference_step not in scores.REFERENCE_STEPS:
        raise UserError(f"reference_step={reference_step}: not a rule; use one of "
                        f"{', '.join(scores.REFERENCE_STEPS)}")
    log = _Progress(progress)
    root = Path(results_root)
    out = Path(out_dir) if out_dir is not None else root / "reports" / grid_name
    curve_reps = min(reps, scores.CURVE_REPS) if curve_reps is None else curve_reps
    timings: dict[str, float] = {}
    tick = time.perf_counter()

    store = load_store(root, cells)
    runs = store.runs
    if runs.empty:
        where = " matching the grid's cells" if cells is not None else ""
        raise UserError(f"no run directories under {root / 'runs'}{where}; train runs first "
                        f"(zsrl train ... results_root={root})")
    if store.set_aside:
        log(f"skipped {len(store.set_aside)} stale record(s) moved aside (<run_dir>.stale-N): "
            f"history, not runs")
    check_unique_runs(runs)
    check_poolable({row.path: store.configs[row.run] for row in runs.itertuples()})
    found = {tuple(r) for r in runs[RUN_KEY].astype(object).itertuples(index=False)}
    missing = sorted({(str(m), str(d), str(ds), str(r), int(s)) for m, d, ds, r, s, *_ in cells}
                     - found) if cells is not None else []
    status = runs["status"].astype(str)
    used = runs[(include_failed | (status != "failed")) & (runs["evals"] > 0)]
    counts = ", ".join(f"{n} {s}" for s, n in status.value_counts().items())
    if used.empty:
        hint = ("; failed runs are left out unless include_failed=True"
                if (status == "failed").any() else "")
        raise UserError(f"none of the {len(runs)} runs under {root / 'runs'} has an evaluation "
                        f"to report ({counts}{hint})")
    log(f"read {len(runs)} runs ({counts}), {len(store.returns):,} returns")
    if len(protocol_versions(used)) > 1:
        log(f"note: these runs record different evaluation protocols "
            f"({', '.join(protocol_versions(used))}; None: before protocol 2); report.md says so "
            f"and CHANGELOG.md says what differs")
    timings["read"] = time.perf_counter() - tick

    tick = time.perf_counter()
    returns = store.returns[store.returns["run"].isin(used["run"].astype(str))]
    task_scores = scores.task_scores(returns)
    cell_table = scores.cell_results(task_scores, used)
    run_best = scores.run_best_results(task_scores)
    settings = like_for_like.cell_settings(used, store.configs)
    curves = scores.learning_curves(task_scores)
    methods = tables.ordered(used["method"].astype(str), "method")
    regimes = tables.ordered(used["regime"].astype(str), "regime")
    timings["scores"] = time.perf_counter() - tick
    log(f"scored {len(task_scores):,} (run, step, task) IQMs; {cell_table['method'].nunique()} "
        f"methods, {len(regimes)} regime(s)")

    tick = time.perf_counter()
    files = list(save_store(store.returns, out / "store", runs).values())
    timings["store"] = time.perf_counter() - tick
    tick = time.perf_counter()
    comparison = tables.paper_comparison(cell_table, run_best=run_best, settings=settings)
    files += list(tables.write_tables(cell_table, out / "tables", methods,
                                      comparison=comparison).values())
    timings["tables"] = time.perf_counter() - tick
    log(f"wrote the store and {len(files) - 3} table files")

    tick = time.perf_counter()
    aggregates: dict[str, dict[str, pd.DataFrame]] = {}
    profiles: dict[str, dict[str, pd.DataFrame]] = {}
    poi: dict[str, dict[str, pd.DataFrame]] = {}
    matrices: dict[str, dict[str, scores.Matrices]] = {}
    by_reference: dict[str, dict[str, dict[str, Any]]] = {}  # {regime: {kind: {protocol: ..}}}
    for regime in regimes:
        aggregates[regime], profiles[regime], poi[regime], matrices[regime] = {}, {}, {}, {}
        normalised: dict[str, dict[str, Any]] = {"aggregates": {}, "profiles": {},
                                                 "matrices": {}}
        for protocol in PROTOCOLS:
            m = scores.score_matrices(task_scores, regime, protocol, methods, max_returns)
            matrices[regime][protocol] = m
            aggregates[regime][protocol] = scores.aggregate_iqm(m.scores, reps, seed)
            profiles[regime][protocol] = scores.performance_profiles(m.scores, reps=curve_reps,
                                                                     seed=seed)
            poi[regime][protocol] = scores.probability_of_improvement(m.scores, curve_reps, seed)
            if reference is not None and reference in m.scores:
                base = (scores.reference_task_bests(task_scores, m, reference, regime,
                                                    max_returns)
                        if reference_step == "task_run_best" else None)
                ratio = scores.reference_normalised(m, reference, base)
                normalised["matrices"][protocol] = ratio
                normalised["aggregates"][protocol] = scores.aggregate_iqm(ratio.scores, reps,
                                                                          seed)
                normalised["profiles"][protocol] = scores.performance_profiles(
                    ratio.scores, REFERENCE_TAUS, reps=curve_reps, seed=seed)
        tables_by_stem = {f"aggregate_iqm_{regime}": aggregates[regime],
                          f"profiles_{regime}": profiles[regime], f"poi_{regime}": poi[regime]}
        if normalised["aggregates"]:
            by_reference[regime] = normalised
            tables_by_stem[f"aggregate_iqm_{regime}_vs_{reference}"] = normalised["aggregates"]
            tables_by_stem[f"profiles_{regime}_vs_{reference}"] = normalised["profiles"]
        for stem, parts in tables_by_stem.items():
            frame = pd.concat([f.assign(protocol=p) for p, f in parts.items()],
                              ignore_index=True)
            path = out / "tables" / f"{stem}.csv"
            write_text(path, frame.to_csv(index=False, lineterminator="\n"))
            files.append(path)
        log(f"rliable aggregates for {regime} ({reps} reps; profiles/PoI {curve_reps} reps)")
    timings["rliable"] = time.perf_counter() - tick

    tick = time.perf_counter()
    fig_dir = out / "figures"
    drawn: dict[str, Any] = {}
    samples = read_diagnostics(used)
    for regime in regimes:
        if all(f.empty for f in aggregates[regime].values()):
            continue  # no task shared by every method: no aggregates (report.md says so)
        drawn[f"aggregate_iqm_{regime}"] = figures.plot_aggregate_iqm(
            aggregates[regime], fig_dir / f"aggregate_iqm_{regime}",
            f"Aggregate IQM, regime {regime} (normalised by max return)")
        drawn[f"profiles_{regime}"] = figures.plot_performance_profiles(
            profiles[regime], fig_dir / f"profiles_{regime}",
            f"Performance profiles, regime {regime}")
        if regime in by_reference:
            shown = tables.display_method(str(reference))
            drawn[f"aggregate_iqm_{regime}_vs_{reference}"] = figures.plot_aggregate_iqm(
                by_reference[regime]["aggregates"],
                fig_dir / f"aggregate_iqm_{regime}_vs_{reference}",
                f"Aggregate IQM, regime {regime}, normalised by {shown} per task")
            drawn[f"profiles_{regime}_vs_{reference}"] = figures.plot_performance_profiles(
                by_reference[regime]["profiles"], fig_dir / f"profiles_{regime}_vs_{reference}",
                f"Performance profiles, regime {regime}, w.r.t. {shown}",
                xlabel=rf"score $\tau$ (IQM / {shown}'s, per task)")
        poi_data = figures.plot_probability_of_improvement(
            poi[regime], fig_dir / f"poi_{regime}",
            f"Probability of improvement, regime {regime}")
        if poi_data is not None:
            drawn[f"poi_{regime}"] = poi_data
    for regime in regimes:
        in_regime = curves[curves["regime"] == regime]
        for domain in tables.ordered(in_regime["domain"], "domain"):
            drawn[f"curves_{regime}_{domain}"] = figures.plot_learning_curves(
                curves, regime, domain, fig_dir / f"curves_{regime}_{domain}", methods)
            values = figures.plot_value_distributions(
                samples, regime, domain, fig_dir / f"values_{regime}_{domain}", methods)
            if values is not None:
                drawn[f"values_{regime}_{domain}"] = values
    files += [fig_dir / f"{name}.{ext}" for name in drawn for ext in figures.FORMATS]
    timings["figures"] = time.perf_counter() - tick
    log(f"drew {len(drawn)} figures")

    report = out / "report.md"
    tops = scores.max_returns_of(tables.ordered(used["domain"].astype(str), "domain"),
                                 max_returns)
    write_text(report, _report_md(out, grid_name, root, runs, used, missing, cell_table,
                                  aggregates, matrices, drawn, regimes, methods, reps,
                                  curve_reps, seed, include_failed, comparison,
                                  len(store.set_aside), reference, by_reference,
                                  reference_step, tops))
    files.append(report)
    tick = time.perf_counter()
    page = html_page.write_html(html_page.Page(
        grid=grid_name, out=out, runs=used, n_found=len(runs),
        configs={run: store.configs[run] for run in used["run"].astype(str)}, cells=cell_table,
        aggregates=aggregates, figures=list(drawn),
        csvs=[p for p in files if p.parent == out / "tables" and p.suffix == ".csv"],
        regimes=regimes, methods=methods, episodes=sorted(set(task_scores["episodes"])),
        max_returns=tops,
        reps=reps, curve_reps=curve_reps, seed=seed,
        comparison=comparison, reference=reference, reference_step=reference_step,
        reference_aggregates={r: v["aggregates"] for r, v in by_reference.items()}))
    files.append(page)
    timings["html"] = time.perf_counter() - tick
    _remove_stale(out, files)
    timings["total"] = time.perf_counter() - log.start
    log(f"report: {report}, {page}")
    return {"out_dir": out, "report": report, "html": page, "files": sorted(set(files)),
            "runs": runs,
            "cells": cell_table, "curves": curves, "aggregates": aggregates,
            "profiles": profiles, "poi": poi, "matrices": matrices, "figures": drawn,
            "missing": missing, "timings": timings, "by_reference": by_reference}


def protocol_versions(runs: pd.DataFrame) -> list[str]:
    """The evaluation protocol versions the runs record, sorted ("None": not recorded)."""
    if "protocol" not in runs:
        return []
    return sorted({"None" if pd.isna(v) else str(int(v)) for v in runs["protocol"]})


def _remove_stale(out: Path, files: list[Path]) -> None:
    """Delete what an earlier build left in tables/ and figures/ that this one did not write
    (e.g. the figure of a method no longer in the grid), so the folder matches report.md."""
    keep = {p.resolve() for p in files}
    for folder in ("tables", "figures"):
        for path in (out / folder).glob("*"):
            if path.is_file() and path.suffix in (".md", ".tex", ".csv", ".png", ".pdf") \
                    and path.resolve() not in keep:
                path.unlink()


def _runs_section(runs: pd.DataFrame, used: pd.DataFrame, missing: list[Cell],
                  include_failed: bool, set_aside: int = 0) -> list[str]:
    """Counts per cell: finished/runs (failed), then failed, empty and missing runs."""
    counts = runs["status"].astype(str).value_counts()
    lines = ["## Runs", ""]
    if set_aside:
        lines += [f"{set_aside} stale record(s) moved aside (`<run_dir>.stale-N`, by "
                  f"`on_stale=rerun`) are history, not runs: skipped.", ""]
    lines += [f"{len(runs)} run director{'ies' if len(runs) != 1 else 'y'}: "
              + ", ".join(f"{n} {s}" for s, n in counts.items())
              + f"; {len(used)} used in the numbers below. Cells: finished/runs found.", ""]
    versions = protocol_versions(used)
    if len(versions) > 1:  # e.g. "2" and "None" (a run from before runs recorded it)
        lines += [f"These runs record different evaluation protocol versions ("
                  f"{', '.join(versions)}; None: not recorded, before protocol 2): "
                  f"CHANGELOG.md says what differs.", ""]
    frame = runs.assign(**{c: runs[c].astype(str) for c in
                           ("method", "domain", "dataset", "regime", "status")})
    for regime in tables.ordered(frame["regime"], "regime"):
        sub = frame[frame["regime"] == regime]
        methods = tables.ordered(sub["method"], "method")
        lines += [f"Regime {regime}:", "",
                  "| Dataset | Domain | " + " | ".join(map(tables.display_method, methods))
                  + " |", "|:--|:--|" + "--:|" * len(methods)]
        cells = {k: g for k, g in sub.groupby(["dataset", "domain", "method"])}
        pairs = tables.sort_paper(sub[["dataset", "domain"]].drop_duplicates(),
                                  ["dataset", "domain"])
        for dataset, domain in pairs.itertuples(index=False):
            texts = []
            for m in methods:
                group = cells.get((dataset, domain, m))
                if group is None:
                    texts.append(tables.MISSING)
                    continue
                n = group["status"].value_counts()
                text = f"{n.get('finished', 0)}/{len(group)}"
                if n.get("failed", 0):
                    text += f" ({n['failed']} failed)"
                if n.get("finished", 0) < len(group):
                    last = group["last_eval"].dropna()
                    text += f", evals to {int(last.max())}" if len(last) else ", no evals"
                texts.append(text)
            lines.append(f"| {tables.display(dataset, 'dataset')} | "
                         f"{tables.display(domain, 'domain')} | " + " | ".join(texts) + " |")
        lines.append("")
    failed = runs[runs["status"].astype(str) == "failed"]
    if len(failed):
        what = "kept in the numbers" if include_failed else "left out of the numbers"
        lines += [f"Failed runs ({what}):", ""]
        lines += [f"- `{r.run}` at step {r.step}: {r.error}" for r in failed.itertuples()]
        lines.append("")
    empty = runs[runs["evals"] == 0]
    if len(empty):
        lines += ["Runs without any evaluation yet:", ""]
        lines += [f"- `{r.run}` ({r.status})" for r in empty.itertuples()]
        lines.append("")
    if missing:
        lines += [f"{len(missing)} runs the grid defines have no run directory yet:", ""]
        lines += [f"- {'/'.join(map(str, c[:4]))} seed {c[4]}" for c in missing[:50]]
        if len(missing) > 50:
            lines.append(f"- ... and {len(missing) - 50} more")
        lines.append("")
    return lines


def _aggregate_md(aggregates: dict[str, pd.DataFrame], matrices: dict[str, scores.Matrices]
                  ) -> list[str]:
    if all(f.empty for f in aggregates.values()):
        return ["No (domain, dataset, task) is shared by every method of this regime, so there "
                "are no aggregates; report the methods separately (a grid per set of methods)."]
    lines = ["| method | IQM, best [95 % CI] | IQM, last [95 % CI] | runs | tasks |",
             "|:--|--:|--:|--:|--:|"]
    best, last = (aggregates[p].set_index("method") for p in PROTOCOLS)
    for method in tables.ordered(set(best.index) | set(last.index), "method"):
        texts = []
        for frame in (best, last):
            if method in frame.index:
                r = frame.loc[method]
                texts.append(f"{r['iqm']:.3f} [{r['ci_low']:.3f}, {r['ci_high']:.3f}]")
            else:
                texts.append("–")
        r = best.loc[method] if method in best.index else last.loc[method]
        lines.append(f"| {tables.display_method(method)} | {texts[0]} | {texts[1]} | "
                     f"{int(r['runs'])} | {int(r['tasks'])} |")
    notes = []
    for protocol, m in matrices.items():
        dropped = {k: v for k, v in m.dropped.items() if v}
        left = {k: v for k, v in m.left_out.items() if v}
        if dropped:
            notes.append(f"{protocol}: seeds dropped to equalise runs per cell: "
                         + ", ".join(f"{tables.display_method(k)} {v}" for k, v in
                                     dropped.items()))
        if left:
            notes.append(f"{protocol}: tasks left out (not run by every method): "
                         + ", ".join(f"{tables.display_method(k)} {v}" for k, v in left.items()))
    return lines + ([""] + [f"- {n}" for n in notes] if notes else [])


def _report_md(out: Path, grid: str, root: Path, runs: pd.DataFrame, used: pd.DataFrame,
               missing: list[Cell], cells: pd.DataFrame,
               aggregates: dict[str, dict[str, pd.DataFrame]],
               matrices: dict[str, dict[str, scores.Matrices]], drawn: dict[str, Any],
               regimes: list[str], methods: list[str], reps: int, curve_reps: int, seed: int,
               include_failed: bool, comparison: pd.DataFrame, set_aside: int,
               reference: str | None = None,
               by_reference: dict[str, dict[str, dict[str, Any]]] | None = None,
               reference_step: str = "task_run_best",
               tops: dict[str, float] | None = None) -> str:
    lines = [f"# Report: {grid}", "",
             f"Generated {now()} from `{root / 'runs'}` by `analysis.build_report`. Methods: "
             f"{', '.join(tables.display_method(m) for m in methods)}.", "",
             "**Protocols.** Per-task score = IQM over a step's evaluation episodes; domain "
             "score = mean over the domain's tasks. *best*: per cell (method, domain, dataset, "
             "regime), the evaluation step whose seed-averaged domain score is highest — the "
             "paper's protocol, selected by rollouts and therefore optimistic. *last*: the last "
             "evaluation step every seed of the cell reached. Tables show mean ± std over seeds "
             "(ddof=1). Aggregates (rliable): per-task IQM / the domain's max return ("
             + ", ".join(f"{d} {v:g}" for d, v in (tops or {}).items())
             + "), IQM over runs × tasks with 95 % "
             f"stratified-bootstrap CIs ({reps} reps; profiles and probability of improvement "
             f"{curve_reps} reps; seed {seed}).", ""]
    lines += _runs_section(runs, used, missing, include_failed, set_aside)
    for regime in regimes:
        lines += [f"## Regime {regime}", "", "### Tables", ""]
        for kind in ("domains", "tasks"):
            for protocol in PROTOCOLS:
                stem = out / "tables" / f"{kind}_{regime}_{protocol}"
                if stem.with_suffix(".md").is_file():
                    lines.append(f"- {kind}, {scores.PROTOCOL_TITLES[protocol]}: "
                                 f"{_links(out, stem, ('md', 'tex', 'csv'))}")
        lines.append("")
        for protocol in PROTOCOLS:
            frame = tables.table_frame(cells, regime, protocol)
            if len(frame):
                lines += ["#" + tables.to_markdown(frame, regime, protocol, False, methods), ""]
        lines += ["### Aggregates (rliable)", ""]
        lines += _aggregate_md(aggregates[regime], matrices[regime]) + [""]
        for name in ("aggregate_iqm", "profiles", "poi"):
            stem = out / "figures" / f"{name}_{regime}"
            if f"{name}_{regime}" in drawn:
                lines += [f"![{name}]({_rel(stem.with_suffix('.png'), out)}) "
                          f"({_links(out, stem, ('pdf',))})", ""]
        lines += [f"CSV: {_links(out, out / 'tables' / f'aggregate_iqm_{regime}', ('csv',))} "
                  f"(IQM), {_links(out, out / 'tables' / f'profiles_{regime}', ('csv',))} "
                  f"(profiles), {_links(out, out / 'tables' / f'poi_{regime}', ('csv',))} "
                  "(probability of improvement)", ""]
        if reference is not None and regime in (by_reference or {}):
            shown = tables.display_method(reference)
            normalised = by_reference[regime]
            lines += [f"### Normalised by {shown} (zero-shot-rl's Figure 2)", "",
                      f"Each method's per-task IQM divided by {shown}'s score on the same "
                      f"(domain, dataset, task), then aggregated as above (1 = {shown}'s "
                      f"score).", "",
                      f"{shown}'s score per task (`reference_step={reference_step}`): "
                      f"{scores.REFERENCE_STEPS[reference_step]}.", ""]
            lines += _aggregate_md(normalised["aggregates"], normalised["matrices"]) + [""]
            unscored = {p: m.unscored for p, m in normalised["matrices"].items() if m.unscored}
            if unscored:
                lines += [f"- tasks left out because {shown} scores 0 there: " + ", ".join(
                    f"{p} {n}" for p, n in unscored.items()), ""]
            for name in (f"aggregate_iqm_{regime}_vs_{reference}",
                         f"profiles_{regime}_vs_{reference}"):
                if name in drawn:
                    stem = out / "figures" / name
                    lines += [f"![{name}]({_rel(stem.with_suffix('.png'), out)}) "
                              f"({_links(out, stem, ('pdf',))}); CSV: "
                              f"{_links(out, out / 'tables' / name, ('csv',))}", ""]
        lines += ["### Learning curves", ""]
        for name in [k for k in drawn if k.startswith(f"curves_{regime}_")]:
            stem = out / "figures" / name
            lines += [f"![{name}]({_rel(stem.with_suffix('.png'), out)}) "
                      f"({_links(out, stem, ('pdf',))})", ""]
        values = [k for k in drawn if k.startswith(f"values_{regime}_")]
        lines += ["### M and Q distributions (paper Figure 1)", ""]
        if not values:
            lines += ["No diagnostics (diagnostics/step_N.npz) in these runs.", ""]
        for name in values:
            stem = out / "figures" / name
            lines += [f"![{name}]({_rel(stem.with_suffix('.png'), out)}) "
                      f"({_links(out, stem, ('pdf',))})", ""]
    stem = out / "tables" / "paper_comparison"
    counts = comparison["like_for_like"].value_counts()
    like = (f" ({int(counts.get(True, 0))} like-for-like, {int(counts.get(False, 0))} not)"
            if len(comparison) else "")
    lines += ["## This run vs the paper", "",
              f"{len(comparison)} (regime, dataset, domain, task, method) rows in common with "
              f"the paper's reported numbers{like}: {_links(out, stem, ('md', 'tex', 'csv'))}. "
              "Both best rules are there: the paper's (one step per cell, by the seed mean) "
              "and each run's own best step (the references' loops).", "",
              "## Store", "",
              "- returns (one row per evaluation episode): [parquet](store/returns.parquet), "
              "[csv](store/returns.csv)", "- runs (one row per run): [csv](store/runs.csv)", ""]
    return "\n".join(lines)
