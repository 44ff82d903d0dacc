"""Coverage statistics of one or several datasets of a domain, and a figure comparing them.

``summarize({name: dataset_path}, spec)`` returns, per dataset: episodes, rows, the returns of the
stored reward (the collection task's), per-dimension observation ranges, and the number of
occupied cells of a coarse grid over a 2-D PCA projection of the standardised observations.
PCA, standardisation and grid bounds are fitted on the pooled datasets, so the cell counts of the
datasets compared together are comparable (a count changes with the comparison set).
``plot_summary`` draws per-dimension ranges and the 2-D projection coloured by dataset.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from zsrl_bench.core.atomic import atomic_open
from zsrl_bench.data.dataset import load_raw
from zsrl_bench.data.exorl import read_episode
from zsrl_bench.envs import DomainSpec

_FIT_ROWS = 50_000  # rows per dataset used to fit the standardisation and the PCA
_PLOT_POINTS = 3000  # projected points per dataset drawn in the figure
_GRID_QUANTILE = 0.001  # grid bounds: pooled 0.1 % / 99.9 % quantiles of the projection


def _sample_rows(n: int, size: int, rng: np.random.Generator) -> np.ndarray:
    return np.sort(rng.choice(n, size, replace=False)) if n > size else np.arange(n)


def occupied_cells(points: np.ndarray, low: np.ndarray, high: np.ndarray, grid: int) -> int:
    """Distinct cells of a grid x grid lattice over [low, high] hit by points [n, 2] (points
    outside the bounds count in the edge cells)."""
    span = np.where(high > low, high - low, 1.0)
    cells = np.clip(((points - low) / span * grid).astype(np.int64), 0, grid - 1)
    return len(np.unique(cells[:, 0] * grid + cells[:, 1]))


def summarize(datasets: dict[str, Path], spec: DomainSpec, grid: int = 20,
              max_episodes: int | None = None, seed: int = 0) -> dict[str, Any]:
    """Coverage statistics of ``datasets`` ({name: folder}), all of domain ``spec``.

    Returns {"datasets": {name: stats}, "explained_variance": [2], "grid": grid, "projection":
    {name: [n, 2] sample for plotting}, "standardised_ranges": {name: ([o] low, [o] high)}}.
    """
    rng = np.random.default_rng(seed)
    raws = {name: load_raw(path, spec, max_episodes) for name, path in datasets.items()}
    fit = np.concatenate([np.asarray(raw.observations[_sample_rows(
        len(raw.observations), _FIT_ROWS, rng)], np.float64) for raw in raws.values()])
    mean, std = fit.mean(axis=0), fit.std(axis=0) + 1e-8
    _, singular, vt = np.linalg.svd((fit - mean) / std, full_matrices=False)
    components = vt[:2].T  # o x 2
    explained = singular[:2] ** 2 / np.sum(singular ** 2)
    projected = {name: ((np.asarray(raw.observations, np.float64) - mean) / std) @ components
                 for name, raw in raws.items()}
    pooled = np.concatenate(list(projected.values()))
    low = np.quantile(pooled, _GRID_QUANTILE, axis=0)
    high = np.quantile(pooled, 1.0 - _GRID_QUANTILE, axis=0)
    stats, plot_points, ranges = {}, {}, {}
    for name, raw in raws.items():
        returns = np.array([float(read_episode(f, ("reward",))["reward"].sum())
                            for f in raw.files])
        obs = np.asarray(raw.observations)
        cells = occupied_cells(projected[name], low, high, grid)
        stats[name] = {
            "episodes": raw.num_episodes, "rows": len(obs),
            "return_mean": float(returns.mean()), "return_std": float(returns.std()),
            "return_min": float(returns.min()), "return_max": float(returns.max()),
            "obs_min": obs.min(axis=0).tolist(), "obs_max": obs.max(axis=0).tolist(),
            "obs_std": obs.std(axis=0).tolist(),
            "occupied_cells": cells, "occupied_fraction": cells / grid ** 2,
        }
        plot_points[name] = projected[name][_sample_rows(len(obs), _PLOT_POINTS, rng)]
        ranges[name] = ((obs.min(axis=0) - mean) / std, (obs.max(axis=0) - mean) / std)
    return {"datasets": stats, "explained_variance": explained.tolist(), "grid": grid,
            "grid_bounds": [low.tolist(), high.tolist()], "projection": plot_points,
            "standardised_ranges": ranges}


def format_summary(summary: dict[str, Any], title: str) -> str:
    """The printed report: one line per dataset, then per-dimension ranges."""
    stats, grid = summary["datasets"], summary["grid"]
    ev = sum(summary["explained_variance"])
    lines = [f"{title}: 2-D PCA of standardised observations ({100 * ev:.0f} % of variance), "
             f"{grid}x{grid} grid fitted on {', '.join(stats)}",
             f"{'dataset':<12s} {'episodes':>8s} {'rows':>9s}  {'return mean ± std':>18s} "
             f"{'[min, max]':>18s}  {'cells':>11s}"]
    for name, s in stats.items():
        lines.append(f"{name:<12s} {s['episodes']:>8d} {s['rows']:>9d}  "
                     f"{s['return_mean']:>9.1f} ± {s['return_std']:<6.1f} "
                     f"[{s['return_min']:>6.1f}, {s['return_max']:>6.1f}]  "
                     f"{s['occupied_cells']:>4d} ({100 * s['occupied_fraction']:4.1f} %)")
    lines.append("observation ranges (min .. max) per dimension:")
    lines.append("dim  " + "".join(f"{name:>20s}" for name in stats))
    for dim in range(len(next(iter(stats.values()))["obs_min"])):
        cells = "".join(f"{s['obs_min'][dim]:>9.2f} ..{s['obs_max'][dim]:>8.2f}"
                        for s in stats.values())
        lines.append(f"{dim:<4d} {cells}")
    return "\n".join(lines)


def plot_summary(summary: dict[str, Any], path: Path, title: str) -> Path:
    """Write a PNG: standardised per-dimension ranges (left), 2-D projection (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summary["datasets"])
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, (ax_range, ax_pca) = plt.subplots(1, 2, figsize=(14, 5.5),
                                           gridspec_kw={"width_ratios": [1.4, 1]})
    width = 0.8 / len(names)
    for j, name in enumerate(names):
        low, high = summary["standardised_ranges"][name]
        x = np.arange(len(low)) + (j - (len(names) - 1) / 2) * width
        ax_range.bar(x, high - low, bottom=low, width=width, color=colours[j % len(colours)],
                     alpha=0.8, label=name)
    ax_range.set_xlabel("observation dimension")
    ax_range.set_ylabel("range, standardised by the pooled mean/std")
    ax_range.set_title("per-dimension ranges (min to max)")
    ax_range.legend()
    (low, high), grid = summary["grid_bounds"], summary["grid"]
    for j, name in enumerate(names):
        points = summary["projection"][name]
        cells = summary["datasets"][name]["occupied_cells"]
        ax_pca.scatter(points[:, 0], points[:, 1], s=3, alpha=0.35,
                       color=colours[j % len(colours)], label=f"{name} ({cells} cells)")
    for edge in np.linspace(low[0], high[0], grid + 1):
        ax_pca.axvline(edge, color="0.85", lw=0.5, zorder=0)
    for edge in np.linspace(low[1], high[1], grid + 1):
        ax_pca.axhline(edge, color="0.85", lw=0.5, zorder=0)
    ev = summary["explained_variance"]
    ax_pca.set_xlabel(f"PC1 ({100 * ev[0]:.0f} %)")
    ax_pca.set_ylabel(f"PC2 ({100 * ev[1]:.0f} %)")
    ax_pca.set_title(f"2-D PCA of states; occupied cells of the {grid}x{grid} grid")
    ax_pca.legend(markerscale=4)
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_open(path, "wb") as handle:
        fig.savefig(handle, format="png", dpi=110)
    plt.close(fig)
    return path
