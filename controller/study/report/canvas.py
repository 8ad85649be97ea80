"""The drawing surface of the report figures: an Agg-backed matplotlib Figure (object API, no pyplot, no
global backend switch), saving at the report's resolution, strategy colours, stage-switch lines and the
y-range of the force-feasibility plot. Not RT-safe (offline rendering)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

DPI = 120
COLORS = {"UC": "0.35", "OPD": "tab:orange", "SMC-MRD": "tab:green", "BLF-MRD": "tab:blue",
          "BLF-MRD-FT": "tab:red"}


def color_of(strategy: str, i: int = 0):
    """Line colour of a strategy; the i-th unknown strategy gets a colour of the default cycle."""
    return COLORS.get(strategy, f"C{(i + 5) % 10}")


def stage_lines(ax, times, label: bool = False) -> None:
    """Dotted vertical lines at the stage switches (legend entry on the first when `label`)."""
    for j, ts in enumerate(times):
        ax.axvline(ts, color="0.55", lw=0.8, ls=":",
                   label=("stage switch" if (label and j == 0) else None))


def new_figure(figsize):
    """A matplotlib Figure on its own Agg canvas (matplotlib is imported here, on first use)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def save(fig, path: Path) -> Path:
    """Tight layout (best effort) and PNG at the report resolution; returns `path`."""
    try:
        fig.tight_layout()
    except Exception:  # noqa: BLE001 - layout is cosmetic; a failed layout must not lose the figure
        pass
    fig.savefig(path, dpi=DPI)
    return path


def band_ylim(lo_arr, hi_arr, extra=(), nominal=None, reach: float = 1.5):
    """Display y-range of the feasibility plot: returns (ylim, clipped).

    ylim spans the attainable band [Dmin, Dmax] and the attainable command `extra` with a 25 % pad; when
    `nominal` (Fd_nom) stays within `reach` band widths of that band the range is widened to show it
    whole (clipped = False), otherwise Fd_nom is cut at the padded band (clipped = True). ylim is None
    when nothing is finite (matplotlib autoscale)."""
    vals = [np.asarray(lo_arr, float), np.asarray(hi_arr, float)] + [np.asarray(e, float) for e in extra]
    fin = np.concatenate([v[np.isfinite(v)].ravel() for v in vals])
    if fin.size == 0:
        return None, False
    lo, hi = float(fin.min()), float(fin.max())
    span = hi - lo if hi > lo else max(1.0, abs(hi))
    ylo, yhi = lo - 0.25 * span, hi + 0.25 * span
    nf = np.asarray(nominal, float) if nominal is not None else np.array([])
    nf = nf[np.isfinite(nf)]
    if nf.size == 0 or (nf.min() >= ylo and nf.max() <= yhi):
        return (ylo, yhi), False
    if nf.min() >= lo - reach * span and nf.max() <= hi + reach * span:
        pad = 0.05 * (max(hi, nf.max()) - min(lo, nf.min()))
        return (min(ylo, nf.min() - pad), max(yhi, nf.max() + pad)), False
    return (ylo, yhi), True


