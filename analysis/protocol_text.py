"""The report's protocol statement, written once: report.md prints it as a paragraph and
report.html as a list, so the two never say different things."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from analysis import tables


@dataclass(frozen=True)
class ProtocolItem:
    """One statement; ``label`` (``best`` / ``last`` / None) is what the writers emphasise."""

    label: str | None
    text: str


def span(values: Iterable[int]) -> str:
    """``10``, ``4–10``, or ``none``."""
    counts = sorted(set(values))
    if not counts:
        return "none"
    return f"{counts[0]:,}" if len(counts) == 1 else f"{counts[0]:,}–{counts[-1]:,}"


def protocol_items(max_returns: Mapping[str, float], episodes: Sequence[int], reps: int,
                   curve_reps: int, seed: int) -> list[ProtocolItem]:
    """The evaluation and aggregation protocol of a report, statement by statement."""
    tops = ", ".join(f"{tables.display(d, 'domain')} {v:g}" for d, v in max_returns.items())
    shown = span(episodes)
    return [
        ProtocolItem("best", "per cell (method, domain, dataset, regime), the evaluation step "
                             "whose seed-averaged domain score is highest (ties: the earliest); "
                             "the paper's protocol, selected by rollouts and therefore "
                             "optimistic."),
        ProtocolItem("last", "the last evaluation step every seed of the cell reached."),
        ProtocolItem(None, "Every table names its protocol; figures show both (best left, last "
                           "right)."),
        ProtocolItem(None, f"Evaluation episodes per task and evaluation: {shown}."),
        ProtocolItem(None, "Per-task score: IQM (interquartile mean) of the evaluation "
                           "episodes' returns, the mean of the middle 50 % "
                           "(scipy.stats.trim_mean(x, 0.25)); domain score: mean over the "
                           "domain's tasks."),
        ProtocolItem(None, "Tables: mean ± std over seeds (ddof=1), best per row in bold, † a "
                           "cell with fewer seeds than the table's most or with unfinished "
                           "runs."),
        ProtocolItem(None, f"Aggregates (rliable): per-task scores divided by the domain's "
                           f"maximum return ({tops}); IQM over all runs × tasks of a method, "
                           f"with 95 % percentile stratified-bootstrap CIs ({reps} reps; "
                           f"profiles and probability of improvement {curve_reps} reps; seed "
                           f"{seed})."),
    ]


def protocol_markdown(items: Sequence[ProtocolItem]) -> str:
    """The statements as one Markdown paragraph headed **Protocols.**"""
    parts = [f"*{i.label}*: {i.text}" if i.label else i.text for i in items]
    return "**Protocols.** " + " ".join(parts)
