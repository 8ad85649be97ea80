"""What an envelope sweep tells: margin maps over pairs of factors (each strategy side by side, the
J_eta_max = eta_max contour marked) and the JSON summary. A map over two factors shows, at each pair of
levels, the WORST margin over every other factor (the envelope is what is safe whatever the others do).
Not RT-safe (whole table, matplotlib).
"""
from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np

from controller.study.envelope.spec import EnvelopeSpec


def _columns(table) -> dict:
    return {name: table.column(name).to_pylist() for name in table.column_names}


def worst_margin_grid(cols: dict, strategy: str, fx: str, fy: str, eta_max: float):
    """Levels of fx and fy and the worst margin Ms = eta_max - J_eta_max over the other factors at each
    pair (NaN where no run finished or every run there failed). Not RT-safe."""
    rows = [k for k, s in enumerate(cols["strategy"]) if s == strategy]
    xs = sorted({cols[f"f_{fx}"][k] for k in rows})
    ys = sorted({cols[f"f_{fy}"][k] for k in rows})
    grid = np.full((len(ys), len(xs)), np.nan)
    for k in rows:
        j = cols["J_eta_max"][k]
        if j is None or not math.isfinite(j):
            continue
        i, m = ys.index(cols[f"f_{fy}"][k]), xs.index(cols[f"f_{fx}"][k])
        ms = eta_max - j
        grid[i, m] = ms if np.isnan(grid[i, m]) else min(grid[i, m], ms)
    return xs, ys, grid


def margin_maps(table, spec: EnvelopeSpec, eta_max: float, out: Path) -> list[Path]:
    """One PNG per pair of numeric grid factors (categorical factors: one map per level), strategies side
    by side; colour = worst margin, the contour Ms = 0 (J_eta_max = eta_max) in black. LHS sweeps are
    shown as scattered points coloured the same way. Not RT-safe."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = _columns(table)
    if not cols:
        return []
    numeric = [f.name for f in spec.factors if not f.categorical]
    categorical = [f for f in spec.factors if f.categorical]
    paths = []
    for fx, fy in itertools.combinations(numeric, 2):
        for combo in itertools.product(*(f.levels for f in categorical)) or [()]:
            keep = [all(cols[f"f_{f.name}"][k] == c for f, c in zip(categorical, combo))
                    for k in range(len(cols["strategy"]))]
            sub = {name: [v for v, kk in zip(vals, keep) if kk] for name, vals in cols.items()}
            fig, axes = plt.subplots(1, len(spec.strategies), figsize=(5.2 * len(spec.strategies), 4.2),
                                     squeeze=False, constrained_layout=True)
            for ax, strategy in zip(axes[0], spec.strategies):
                _panel(ax, sub, strategy, fx, fy, eta_max, spec.sampling)
            tag = "_".join(f"{f.name}-{c}" for f, c in zip(categorical, combo))
            fig.suptitle(f"worst margin eta_max - J_eta_max over the other factors{(' (' + tag + ')') if tag else ''}")
            path = out / f"margin_{fx}_{fy}{('_' + tag) if tag else ''}.png"
            fig.savefig(path, dpi=110)
            plt.close(fig)
            paths.append(path)
    return paths


def _panel(ax, cols, strategy, fx, fy, eta_max, sampling):
    import matplotlib.pyplot as plt

    lim = 0.05
    if sampling == "grid":
        xs, ys, grid = worst_margin_grid(cols, strategy, fx, fy, eta_max)
        im = ax.pcolormesh(xs, ys, grid, shading="nearest", cmap="RdYlGn", vmin=-lim, vmax=lim)
        if len(xs) > 1 and len(ys) > 1 and np.nanmin(grid) < 0 < np.nanmax(grid):
            cs = ax.contour(xs, ys, grid, levels=[0.0], colors="k", linewidths=1.5)
            ax.clabel(cs, fmt={0.0: "J = eta_max"}, fontsize=8)
    else:
        rows = [k for k, s in enumerate(cols["strategy"]) if s == strategy and cols["J_eta_max"][k] is not None]
        ms = [eta_max - cols["J_eta_max"][k] for k in rows]
        im = ax.scatter([cols[f"f_{fx}"][k] for k in rows], [cols[f"f_{fy}"][k] for k in rows], c=ms,
                        cmap="RdYlGn", vmin=-lim, vmax=lim, edgecolors=["k" if m < 0 else "none" for m in ms])
    plt.colorbar(im, ax=ax, label="margin Ms")
    ax.set_xlabel(fx)
    ax.set_ylabel(fy)
    ax.set_title(strategy)


def summary(table, spec: EnvelopeSpec, eta_max: float, run_info: dict) -> dict:
    """The JSON summary: the run counts, and per strategy the finished and failed runs, the worst margin
    and its point, the share of safe points (J_eta_max <= eta_max) and of actuator-bound worst instants.
    Not RT-safe."""
    cols = _columns(table)
    per = {}
    for strategy in spec.strategies:
        rows = [k for k, s in enumerate(cols.get("strategy", [])) if s == strategy]
        ok = [k for k in rows if not cols["error"][k]]
        entry = {"runs": len(rows), "failed": len(rows) - len(ok)}
        if ok:
            worst = min(ok, key=lambda k: eta_max - cols["J_eta_max"][k])
            bound = [cols["actuator_bound"][k] for k in ok if cols["actuator_bound"][k] is not None]
            entry.update(
                worst_Ms=eta_max - cols["J_eta_max"][worst],
                worst_point={f.name: cols[f"f_{f.name}"][worst] for f in spec.factors},
                safe_share=sum(cols["J_eta_max"][k] <= eta_max for k in ok) / len(ok),
                actuator_bound_share=(sum(bound) / len(bound)) if bound else None)
        per[strategy] = entry
    return {"schema": "hoist-envelope/1", "eta_max": eta_max, "sampling": spec.sampling,
            "factors": {f.name: list(f.levels) if f.levels else [f.lo, f.hi] for f in spec.factors},
            "disturbance": spec.disturbance, **run_info, "strategies": per}
