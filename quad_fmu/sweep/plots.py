"""Figures of a sweep: a heatmap over the first two grid parameters (one panel per
value of further grid parameters), box plots over each random parameter, a line
over a single grid parameter; the runs where the vehicle was lost marked."""
from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from .spec import SweepSpec


def _label(v) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def _value(r, metric: str):
    """The metric of a run that flew to the end (lost runs are marked, not coloured:
    their errors would set the colour scale)."""
    v = r.get(metric)
    return np.nan if v is None or r["status"] != "ok" or r["lost"] else float(v)


def _heatmap_cells(rows, gx, gy, rest, panel, metric: str):
    """Per cell of a heatmap panel: the mean metric of the runs not lost, the fraction
    lost, and whether any run ended in an error."""
    M = np.full((len(gy.values), len(gx.values)), np.nan)
    L = np.zeros_like(M)
    E = np.zeros_like(M)
    for i, yv in enumerate(gy.values):
        for j, xv in enumerate(gx.values):
            cell = [r for r in rows if r[gx.name] == xv and r[gy.name] == yv
                    and all(r[d.name] == p for d, p in zip(rest, panel))]
            vals = [_value(r, metric) for r in cell if np.isfinite(_value(r, metric))]
            M[i, j] = np.mean(vals) if vals else np.nan
            L[i, j] = np.mean([bool(r["lost"]) for r in cell]) if cell else 0
            E[i, j] = any(r["status"] != "ok" for r in cell)
    return M, L, E


def _heatmap(plt, rows, spec: SweepSpec, metric: str, out: Path) -> Path:
    """The heatmap over the first two grid parameters, a panel per value of the further
    ones (at most 12); writes heatmap.png."""
    grid = spec.grid
    gx, gy, rest = grid[0], grid[1], grid[2:]
    panels = list(itertools.product(*(d.values for d in rest))) or [()]
    panels = panels[:12]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.5 * len(panels) + 1, 4),
                             squeeze=False)
    finite = [_value(r, metric) for r in rows if np.isfinite(_value(r, metric))]
    vmin, vmax = (min(finite), max(finite)) if finite else (0, 1)
    im = None
    for ax, panel in zip(axes[0], panels):
        M, L, E = _heatmap_cells(rows, gx, gy, rest, panel, metric)
        im = ax.imshow(M, origin="lower", aspect="auto", cmap="viridis",
                       vmin=vmin, vmax=vmax)
        for i, j in zip(*np.nonzero(L > 0)):
            ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="xx",
                                       edgecolor="red", lw=0))
            ax.text(j, i, f"lost\n{L[i, j]:.0%}" if L[i, j] < 1 else "lost",
                    ha="center", va="center", color="red", fontsize=7)
        for i, j in zip(*np.nonzero(E)):
            ax.text(j, i - 0.3, "error", ha="center", va="center", color="k", fontsize=6)
        ax.set_xticks(range(len(gx.values)), [_label(v) for v in gx.values],
                      rotation=45, fontsize=7)
        ax.set_yticks(range(len(gy.values)), [_label(v) for v in gy.values], fontsize=7)
        ax.set_xlabel(gx.name + (" (scale)" if gx.scale else ""))
        if ax is axes[0][0]:
            ax.set_ylabel(gy.name + (" (scale)" if gy.scale else ""))
        ax.set_title(", ".join(f"{d.name} = {_label(p)}" for d, p in zip(rest, panel))
                     or spec.name, fontsize=9)
    fig.colorbar(im, ax=axes[0].tolist(), label=metric)
    fig.suptitle(f"{spec.name}: {metric} (mean over the runs not lost; red hatch: "
                 f"lost, with the fraction)",
                 fontsize=10)
    path = out / "heatmap.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _line(plt, rows, spec: SweepSpec, metric: str, out: Path) -> Path:
    """The metric over the single grid parameter, lost runs marked; writes line.png."""
    g = spec.grid[0]
    fig, ax = plt.subplots(figsize=(6, 4))
    xs = list(range(len(g.values))) if not g.numeric else list(g.values)
    ys = [_value(next(r for r in rows if r[g.name] == v), metric) for v in g.values]
    ax.plot(xs, ys, "o-")
    for x, v in zip(xs, g.values):
        if any(r["lost"] for r in rows if r[g.name] == v):
            ax.axvspan(x - 0.5 if not g.numeric else x, x + 0.5 if not g.numeric else x,
                       color="red", alpha=0.2)
            ax.plot([x], [np.nanmax(ys) if np.isfinite(ys).any() else 0], "rx")
    if not g.numeric:
        ax.set_xticks(xs, [_label(v) for v in g.values])
    ax.set_xlabel(g.name)
    ax.set_ylabel(metric)
    ax.set_title(f"{spec.name}: red x = lost")
    path = out / "line.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _boxplots(plt, rows, spec: SweepSpec, metric: str, out: Path) -> Path:
    """Box plots of the metric over the quintiles of each random parameter, lost runs
    and errors marked; writes boxplots.png."""
    rnd = spec.random
    fig, axes = plt.subplots(1, len(rnd), figsize=(4.5 * len(rnd), 4), squeeze=False)
    for ax, d in zip(axes[0], rnd):
        xs = np.array([r[d.name] for r in rows], dtype=float)
        ys = np.array([_value(r, metric) for r in rows])
        edges = np.quantile(xs, np.linspace(0, 1, 6))
        idx = np.clip(np.searchsorted(edges, xs, side="right") - 1, 0, 4)
        groups = [ys[(idx == k) & np.isfinite(ys)] for k in range(5)]
        ax.boxplot(groups)
        ax.set_xticks(range(1, 6), [f"{edges[k]:.3g}-\n{edges[k + 1]:.3g}"
                                    for k in range(5)])
        lost = np.array([bool(r["lost"]) or r["status"] != "ok" for r in rows])
        if lost.any():
            top = np.nanmax(ys) * 1.05 if np.isfinite(ys).any() else 1.0
            ax.plot(idx[lost] + 1 + 0.1 * np.random.default_rng(0).standard_normal(
                lost.sum()), np.full(lost.sum(), top), "rx", label="lost or error")
            ax.legend(fontsize=7)
        ax.set_xlabel(f"{d.name} ({d.definition.get('distribution')}), quintiles")
        ax.set_ylabel(metric)
        ax.tick_params(axis="x", labelsize=6)
    fig.suptitle(f"{spec.name}: {metric} over {spec.samples} samples"
                 + (" x grid points" if spec.grid else ""), fontsize=10)
    path = out / "boxplots.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_sweep(table, spec: SweepSpec, out_dir, metric: str | None = None) -> list[Path]:
    """Write the figures of a finished sweep to ``out_dir``; returns their paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    metric = metric or spec.plot_metric
    rows = table.to_pylist()
    out = Path(out_dir)
    paths = []
    grid, rnd = spec.grid, spec.random
    if len(grid) >= 2:
        paths.append(_heatmap(plt, rows, spec, metric, out))
    elif len(grid) == 1 and not rnd:
        paths.append(_line(plt, rows, spec, metric, out))
    if rnd:
        paths.append(_boxplots(plt, rows, spec, metric, out))
    return paths
