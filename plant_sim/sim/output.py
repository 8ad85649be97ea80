"""Writing simulation results: results.json (schema hoist-results/1), time-series CSV and PNG plots.
Not RT-safe."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

RESULTS_SCHEMA = "hoist-results/1"
RUN_KEYS = ("J_eta_max", "Ms", "Tv_s", "J_eta_tilde_rms", "J_dT_max_kN", "J_dT_rms_kN", "stages", "wall_s")


def run_entry(indices: dict, **extra) -> dict:
    """One RUN of the results schema (keys exactly RUN_KEYS, plus any extension keys given)."""
    out = {k: indices[k] for k in RUN_KEYS}
    out.update(extra)
    return out


def write_results(path: Path, config_hash: str, runs: dict, **top) -> dict:
    """Write (or merge into) results.json; returns the document."""
    path = Path(path)
    doc = {"schema": RESULTS_SCHEMA, "config_hash": config_hash, "runs": {}}
    if path.exists():
        old = json.loads(path.read_text())
        # runs of another plant configuration are not merged either (plant_config_hash, when given)
        if (old.get("schema") == RESULTS_SCHEMA and old.get("config_hash") == config_hash
                and old.get("plant_config_hash") == top.get("plant_config_hash")):
            doc = old
    doc["runs"].update(runs)
    doc.update(top)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=2, sort_keys=False) + "\n")
    return doc


def write_timeseries_csv(path: Path, data: dict, every: int = 1) -> None:
    """CSV of the recorded channels (SI units; header names the unit), every `every`-th sample."""
    from plant_sim.model.galerkin import REC_CHANNELS

    units = {"t": "s", "l": "m", "T1": "N", "T2": "N", "eta": "1", "eta_tilde": "1", "dTd": "N", "xm1": "m",
             "xm2": "m", "xm1_dot": "m/s", "xm2_dot": "m/s", "Fm1": "N", "Fm2": "N", "I1": "A", "I2": "A", "y": "m"}
    cols = list(REC_CHANNELS)
    arr = np.column_stack([data[c][::every] for c in cols])
    header = ",".join(f"{c} [{units[c]}]" for c in cols)
    np.savetxt(path, arr, delimiter=",", header=header, comments="", fmt="%.10g")


def plot_run(out_dir: Path, data: dict, eta_max: float, title: str, profile=None) -> list[Path]:
    """PNG plots: rope tensions; eta with the +/-eta_max band and the margin; dTd. Returns paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t = data["t"]
    paths = []

    def label(ax, ylabel, heading=None, legend=False, xlabel=True):
        """Stage boundaries, axis labels, the heading and the grid of one panel."""
        if profile is not None:
            for ts in (profile.t1, profile.t2):
                ax.axvline(ts, color="0.6", lw=0.8, ls=":")
        if xlabel:
            ax.set_xlabel("t [s]")
        ax.set_ylabel(ylabel)
        if heading is not None:
            ax.set_title(f"{heading} - {title}")
        if legend:
            ax.legend(loc="best")
        ax.grid(alpha=0.3)

    def save(fig, name):
        fig.tight_layout()
        p = out_dir / name
        fig.savefig(p, dpi=120)
        plt.close(fig)
        paths.append(p)

    fig, ax = plt.subplots(figsize=(8, 3.6))
    ax.plot(t, data["T1"] / 1e3, label="T1 (rope 1)", lw=0.9)
    ax.plot(t, data["T2"] / 1e3, label="T2 (rope 2)", lw=0.9)
    label(ax, "tension [kN]", "Rope tensions", legend=True)
    save(fig, "tensions.png")

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 5.2), sharex=True)
    ax1.plot(t, data["eta"], lw=0.9, label="eta")
    ax1.axhline(eta_max, color="r", ls="--", lw=0.9, label=f"+/-{eta_max:g} limit")
    ax1.axhline(-eta_max, color="r", ls="--", lw=0.9)
    ax1.fill_between(t, -eta_max, eta_max, color="g", alpha=0.06)
    label(ax1, "eta [-]", "Tension imbalance", legend=True, xlabel=False)
    ax2.plot(t, eta_max - np.abs(data["eta"]), lw=0.9, color="C2")
    ax2.axhline(0.0, color="r", lw=0.8)
    label(ax2, "margin eta_max - |eta| [-]")
    save(fig, "eta.png")

    fig, ax = plt.subplots(figsize=(8, 3.4))
    ax.plot(t, data["dTd"] / 1e3, lw=0.9, color="C3")
    label(ax, "dTd = T1d - T2d [kN]", "Dynamic tension difference")
    save(fig, "dTd.png")
    return paths
