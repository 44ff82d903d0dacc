"""Report figures (matplotlib, Agg backend), each saved as PNG and PDF.

Every ``plot_*`` function draws one figure from already computed data and returns the data it
drew (a DataFrame), so tests can check the numbers behind each figure.

    plot_aggregate_iqm          rliable IQM with 95 % CIs per method, one panel per protocol
    plot_performance_profiles   fraction of runs x tasks above tau, with CI bands
    plot_probability_of_improvement   P(X > Y) with CIs per pair (needs >= 2 methods)
    plot_learning_curves        domain score vs updates: one subplot per dataset, a line per
                                method (seed mean ± std)
    plot_value_distributions    paper Figure 1: M and Q samples at the last diagnostics step,
                                pooled over tasks and seeds, per method (violins)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from analysis.scores import PROTOCOLS  # noqa: E402
from analysis.tables import display, display_method, ordered, paper_order  # noqa: E402
from zsrl_bench.core.atomic import atomic_open  # noqa: E402

PANEL_TITLES = {"best": "best evaluation (optimistic)", "last": "last evaluation"}
FORMATS = ("png", "pdf")
DPI = 130
VIOLIN_QUANTILES = np.linspace(0.0, 1.0, 1000)


def method_colors(methods: Sequence[str]) -> dict[str, tuple[float, ...]]:
    """A fixed colour per method: its position in the paper's order of all known methods."""
    known = ordered([*paper_order("method"), *methods], "method")
    palette = plt.get_cmap("tab10")
    return {m: palette(known.index(m) % 10) for m in methods}


def save_figure(fig: Figure, stem: str | Path) -> list[Path]:
    """Write ``<stem>.png`` and ``<stem>.pdf`` atomically, close the figure; the paths."""
    paths = []
    for fmt in FORMATS:
        path = Path(f"{stem}.{fmt}")
        with atomic_open(path, "wb", durable=False) as handle:
            fig.savefig(handle, format=fmt, dpi=DPI, bbox_inches="tight")
        paths.append(path)
    plt.close(fig)
    return paths


def _protocol_panels(n_rows: int, height_per_row: float = 0.45, width: float = 11.0,
                     sharex: bool = True) -> tuple[Figure, np.ndarray]:
    fig, axes = plt.subplots(1, len(PROTOCOLS), figsize=(width, 1.4 + height_per_row * n_rows),
                             sharex=sharex, squeeze=False)
    return fig, axes[0]


def plot_aggregate_iqm(aggregates: Mapping[str, pd.DataFrame], stem: str | Path,
                       title: str = "") -> pd.DataFrame:
    """{protocol: aggregate_iqm frame} -> horizontal 95 % CIs with the IQM marked."""
    data = pd.concat([f.assign(protocol=p) for p, f in aggregates.items()], ignore_index=True)
    methods = ordered(data["method"], "method")
    colors = method_colors(methods)
    fig, axes = _protocol_panels(len(methods), width=10.0, sharex=False)
    for ax, protocol in zip(axes, PROTOCOLS, strict=True):
        frame = data[data["protocol"] == protocol].set_index("method")
        for y, m in enumerate(methods):
            if m not in frame.index:
                continue
            r = frame.loc[m]
            ax.barh(y, r["ci_high"] - r["ci_low"], left=r["ci_low"], height=0.6,
                    color=colors[m], alpha=0.45)
            ax.plot([r["iqm"]] * 2, [y - 0.3, y + 0.3], color=colors[m], lw=2.5)
            ax.annotate(f"{r['iqm']:.3f}", (r["ci_high"], y), xytext=(4, 0),
                        textcoords="offset points", va="center", fontsize=8)
        ax.set_yticks(range(len(methods)), [display_method(m) for m in methods])
        ax.invert_yaxis()
        if len(frame):
            low, high = frame["ci_low"].min(), frame["ci_high"].max()
            pad = max(0.0, 0.05 - (high - low)) / 2 + 0.01
            ax.set_xlim(low - pad, high + pad + 0.08 * max(high - low, 0.05))  # room for labels
        runs_tasks = ""
        if len(frame):
            runs = "/".join(str(v) for v in sorted(set(frame["runs"])))
            runs_tasks = (f"\n{int(frame['tasks'].iloc[0])} tasks, {runs} "
                          f"run{'s' if runs != '1' else ''} per method")
        ax.set_title(f"{PANEL_TITLES[protocol]}{runs_tasks}", fontsize=10)
        ax.set_xlabel("IQM of normalised score (95 % stratified-bootstrap CI)")
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    save_figure(fig, stem)
    return data


def plot_performance_profiles(profiles: Mapping[str, pd.DataFrame], stem: str | Path,
                              title: str = "",
                              xlabel: str = r"normalised score $\tau$ (return / max return)"
                              ) -> pd.DataFrame:
    """{protocol: performance_profiles frame} -> one line per method with its CI band."""
    data = pd.concat([f.assign(protocol=p) for p, f in profiles.items()], ignore_index=True)
    methods = ordered(data["method"], "method")
    colors = method_colors(methods)
    fig, axes = plt.subplots(1, len(PROTOCOLS), figsize=(11, 4.2), sharey=True, squeeze=False)
    for ax, protocol in zip(axes[0], PROTOCOLS, strict=True):
        frame = data[data["protocol"] == protocol]
        for m in methods:
            line = frame[frame["method"] == m]
            if line.empty:
                continue
            ax.plot(line["tau"], line["fraction"], color=colors[m], lw=2, label=display_method(m))
            ax.fill_between(line["tau"], line["ci_low"], line["ci_high"], color=colors[m],
                            alpha=0.2, lw=0)
        ax.set_title(PANEL_TITLES[protocol], fontsize=10)
        ax.set_xlabel(xlabel)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel(r"fraction of runs $\times$ tasks with score $> \tau$")
    if methods:
        axes[0, -1].legend(fontsize=8, loc="upper right")
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    save_figure(fig, stem)
    return data


def plot_probability_of_improvement(pois: Mapping[str, pd.DataFrame], stem: str | Path,
                                    title: str = "") -> pd.DataFrame | None:
    """{protocol: probability_of_improvement frame} -> CI per pair; None (no figure) when no
    pair exists (fewer than two methods)."""
    data = pd.concat([f.assign(protocol=p) for p, f in pois.items()], ignore_index=True)
    if data.empty:
        return None
    pairs = list(dict.fromkeys(zip(data["x"], data["y"], strict=True)))
    colors = method_colors(ordered(set(data["x"]) | set(data["y"]), "method"))
    fig, axes = _protocol_panels(len(pairs), height_per_row=0.38, width=10.5)
    for ax, protocol in zip(axes, PROTOCOLS, strict=True):
        frame = data[data["protocol"] == protocol].set_index(["x", "y"])
        for y, pair in enumerate(pairs):
            if pair not in frame.index:
                continue
            r = frame.loc[pair]
            ax.barh(y, r["ci_high"] - r["ci_low"], left=r["ci_low"], height=0.6,
                    color=colors[pair[0]], alpha=0.45)
            ax.plot([r["poi"]] * 2, [y - 0.3, y + 0.3], color=colors[pair[0]], lw=2.5)
        ax.axvline(0.5, color="grey", ls="--", lw=1)
        ax.set_yticks(range(len(pairs)),
                      [f"P({display_method(x)} > {display_method(y)})" for x, y in pairs])
        ax.invert_yaxis()
        ax.set_xlim(0, 1)
        ax.set_title(PANEL_TITLES[protocol], fontsize=10)
        ax.set_xlabel("probability of improvement (95 % CI)")
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    save_figure(fig, stem)
    return data


def plot_learning_curves(curves: pd.DataFrame, regime: str, domain: str, stem: str | Path,
                         methods: Sequence[str] | None = None) -> pd.DataFrame:
    """Domain score (seed mean ± std) against updates; one subplot per dataset of ``domain``."""
    data = curves[(curves["regime"] == regime) & (curves["domain"] == domain)]
    datasets = ordered(data["dataset"], "dataset")
    methods = [m for m in (methods or ordered(data["method"], "method"))
               if m in set(data["method"])]
    colors = method_colors(methods)
    cols = min(len(datasets), 4)
    rows = -(-len(datasets) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols + 0.6, 3.0 * rows + 0.6),
                             squeeze=False, sharey=True)
    for ax, dataset in zip(axes.ravel(), datasets, strict=False):
        for m in methods:
            line = data[(data["dataset"] == dataset) & (data["method"] == m)].sort_values("step")
            if line.empty:
                continue
            std = line["std"].fillna(0).to_numpy()
            ax.plot(line["step"], line["mean"], color=colors[m], lw=1.6, label=display_method(m))
            ax.fill_between(line["step"], line["mean"] - std, line["mean"] + std,
                            color=colors[m], alpha=0.18, lw=0)
        ax.set_title(display(dataset, "dataset"), fontsize=10)
        ax.set_xlim(left=0)  # both axes from 0: a curve's height and progress read honestly
        ax.set_ylim(bottom=0)
        ax.set_xlabel("updates")
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 3))
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(datasets):]:
        ax.set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel("domain score (IQM return)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=max(len(methods), 1), fontsize=9,
               bbox_to_anchor=(0.5, -0.02), frameon=False)
    seeds = "/".join(str(v) for v in sorted(set(data["n_seeds"])))
    fig.suptitle(f"{display(domain, 'domain')}, regime {regime}: learning curves "
                 f"(mean ± std over {seeds} seed{'s' if seeds != '1' else ''})", fontsize=11)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    save_figure(fig, stem)
    return data.reset_index(drop=True)


def _signed_log(x: np.ndarray) -> np.ndarray:
    """sign(x) log10(1 + |x|): linear near 0, logarithmic for large magnitudes of either sign."""
    return np.sign(x) * np.log10(1.0 + np.abs(x))


def _signed_log_ticks(ax: plt.Axes, shapes: list[np.ndarray]) -> None:
    """Ticks 0, ±1, ±10, ... in the data's range, thinned to at most ~9 on the axis."""
    low = min(float(v.min()) for v in shapes)
    high = max(float(v.max()) for v in shapes)
    gap = max(high - low, 1e-9) / 9
    ticks = [s * 10.0**k for k in range(12) for s in (1, -1)]
    ticks = sorted((t for t in ticks if low - 0.2 <= float(_signed_log(np.array(t))) <= high + 0.2),
                   key=abs)
    kept = [0.0] if low - 0.2 <= 0 <= high + 0.2 else []
    for t in ticks:
        y = float(_signed_log(np.array(t)))
        if all(abs(y - float(_signed_log(np.array(k)))) >= gap for k in kept):
            kept.append(t)
    kept.sort()
    ax.set_yticks(_signed_log(np.array(kept)), [f"{t:g}" for t in kept])


def plot_value_distributions(samples: pd.DataFrame, regime: str, domain: str, stem: str | Path,
                             methods: Sequence[str] | None = None) -> pd.DataFrame | None:
    """Paper Figure 1: violins of M = F(s0,a0,z)ᵀB(s+) and Q = F(s,π(s,z),z)ᵀz per method.

    Rows M and Q, one column per dataset; each violin pools the method's samples over the
    domain's tasks and seeds at each run's last diagnostics step. The y axis is
    sign(x) log10(1 + |x|), since the paper's point is that some methods produce enormous and
    negative values (a positive measure M should have neither). Returns the
    pooled values (dataset, method, kind, value), or None when the domain has no samples.
    """
    data = samples[(samples["regime"].astype(str) == regime)
                   & (samples["domain"].astype(str) == domain)]
    if data.empty:
        return None
    data = data.assign(dataset=data["dataset"].astype(str), method=data["method"].astype(str),
                       kind=data["kind"].astype(str))
    datasets = ordered(data["dataset"], "dataset")
    methods = [m for m in (methods or ordered(data["method"], "method"))
               if m in set(data["method"])]
    colors = method_colors(methods)
    kinds = [k for k in ("M", "Q") if k in set(data["kind"])]
    groups = {key: g["value"].to_numpy() for key, g in
              data.groupby(["kind", "dataset", "method"], observed=True, sort=False)}
    fig, axes = plt.subplots(len(kinds), len(datasets),
                             figsize=(max(3.2, 0.55 * len(methods) + 1.2) * len(datasets) + 0.5,
                                      3.0 * len(kinds) + 0.6), squeeze=False)
    pooled = []
    for i, kind in enumerate(kinds):
        for j, dataset in enumerate(datasets):
            ax = axes[i, j]
            names = [m for m in methods if (kind, dataset, m) in groups]
            for m in names:
                pooled.append(pd.DataFrame({"dataset": dataset, "method": m, "kind": kind,
                                            "value": groups[kind, dataset, m]}))
            if names:
                # Violins of signed log10(1 + |x|), so the density is drawn in the axis' scale;
                # 1,000 quantiles per violin draw the same shape as every sample, much faster.
                shapes = [_signed_log(np.quantile(groups[kind, dataset, m], VIOLIN_QUANTILES))
                          for m in names]
                parts = ax.violinplot(shapes, showmedians=True, showextrema=False)
                for body, m in zip(parts["bodies"], names, strict=True):
                    body.set_facecolor(colors[m])
                    body.set_edgecolor("black")
                    body.set_linewidth(0.4)
                    body.set_alpha(0.65)
                parts["cmedians"].set_color("black")
                ax.set_xticks(range(1, len(names) + 1), [display_method(m) for m in names],
                              fontsize=8, rotation=30)
                _signed_log_ticks(ax, shapes)
            ax.axhline(0, color="grey", lw=0.8, ls="--")
            ax.grid(axis="y", alpha=0.3)
            if i == 0:
                ax.set_title(display(dataset, "dataset"), fontsize=10)
            if j == 0:
                ax.set_ylabel({"M": r"$M^{\pi_z} = F^\top B$", "Q": r"$Q_z = F^\top z$"}[kind])
    fig.suptitle(f"{display(domain, 'domain')}, regime {regime}: M and Q at the last "
                 "diagnostics step (pooled over tasks and seeds)", fontsize=11)
    fig.tight_layout()
    save_figure(fig, stem)
    return pd.concat(pooled, ignore_index=True)
