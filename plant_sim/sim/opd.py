"""Optimised passive damping search (docs/method.md §7.3), made cheap by coarse-to-fine refinement in parallel.

J_OPD(cp) = 0.5 J_eta_max(cp) / J_eta_max(0) + 0.5 J_dT_rms(cp) / J_dT_rms(0) on the nominal case.
Level 0 evaluates a uniform grid over [0, cp_max]; every further level evaluates a grid ten times
finer (the last one at cp_step) over +/- one previous step around the best point so far. This finds
the optimum of the 10 N*s/m grid the paper sweeps with ~70 simulations instead of ~10,000, provided
J_OPD is unimodal at the coarse scale (the curve is written out so that can be checked). Not RT-safe.
"""
from __future__ import annotations

import json
import math
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from plant_sim.config import Config
from plant_sim.sim.engine import Plant, simulate
from plant_sim.sim.strategies import OptimisedPassive, Uncontrolled


def _evaluate(args):
    cfg, cp = args
    plant = Plant.from_config(cfg)
    strat = Uncontrolled() if cp == 0.0 else OptimisedPassive(cp)
    ind = simulate(plant, strat).indices
    return cp, ind["J_eta_max"], ind["J_dT_rms_kN"]


def _levels(cp_max: float, cp_step: float, n0: int = 20) -> list[float]:
    steps = [cp_max / n0]
    while steps[-1] / 10.0 > cp_step * (1 + 1e-9):
        steps.append(steps[-1] / 10.0)
    steps.append(cp_step)
    return steps


def opd_search(cfg: Config, jobs: int = 2, progress=None) -> dict:
    """Return {cp_opt, J_opd_opt, J_eta_max_opt, J_dT_rms_kN_opt, evaluated: [[cp, J_opd, J_eta_max, J_dT_rms_kN]]}."""
    cp_max, cp_step = cfg["opd"]["cp_max"], cfg["opd"]["cp_step"]
    values = cfg.as_dict()
    cache: dict[float, tuple[float, float]] = {}

    def run(cps, pool):
        todo = sorted({round(c / cp_step) * cp_step for c in cps if 0.0 <= c <= cp_max} - set(cache))
        for cp, je, jd in pool.map(_evaluate, [(cfg, c) for c in todo]):
            cache[cp] = (je, jd)
            if progress:
                progress(cp)

    with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
        steps = _levels(cp_max, cp_step)
        run([0.0] + list(np.arange(0.0, cp_max + 0.5 * steps[0], steps[0])), pool)
        je0, jd0 = cache[0.0]

        def J(cp):
            je, jd = cache[cp]
            # J_OPD = 0.5 J_eta_max(cp)/J_eta_max(0) + 0.5 J_dT_rms(cp)/J_dT_rms(0)
            return 0.5 * je / je0 + 0.5 * jd / jd0

        for prev, step in zip(steps[:-1], steps[1:]):
            best = min(cache, key=J)
            n = int(math.ceil(prev / step))
            run([best + k * step for k in range(-n, n + 1)], pool)
    best = min(cache, key=J)
    evaluated = [[cp, J(cp), cache[cp][0], cache[cp][1]] for cp in sorted(cache)]
    return {"cp_opt": best, "J_opd_opt": J(best), "J_eta_max_opt": cache[best][0],
            "J_dT_rms_kN_opt": cache[best][1], "J_eta_max_uc": je0, "J_dT_rms_kN_uc": jd0,
            "n_simulations": len(cache), "cp_max": cp_max, "cp_step": cp_step, "evaluated": evaluated}


def plot_opd(result: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ev = np.array(result["evaluated"])
    fig, ax = plt.subplots(figsize=(7, 3.8))
    ax.plot(ev[:, 0] / 1e3, ev[:, 1], ".-", lw=0.8, ms=3)
    ax.axvline(result["cp_opt"] / 1e3, color="r", ls="--", lw=0.8,
               label=f"cp_opt = {result['cp_opt']:.0f} N*s/m, J = {result['J_opd_opt']:.4f}")
    ax.set_xlabel("cp [kN*s/m]")
    ax.set_ylabel("J_OPD [-]")
    ax.set_title("Optimised passive damping search (nominal case)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_opd(result: dict, out_dir: Path) -> tuple[Path, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    j = out_dir / "opd.json"
    j.write_text(json.dumps(result, indent=2) + "\n")
    return j, plot_opd(result, out_dir / "opd_search.png")
