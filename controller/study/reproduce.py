"""`hoistctl reproduce`: the complete numerical study of docs/method.md §9 with one command.

Phases: (1) OPD damping search (coarse to fine; skipped with --quick, which uses opd.cp);
(2) all independent runs in parallel on every core: the nominal comparison of UC, OPD, SMC-MRD,
BLF-MRD (paper formulation and gains) and BLF-MRD-FT (feedthrough formulation), the 15-case
sensitivity, dt halving for every strategy, and the modal study (the N = 4 BLF-MRD-FT closed-loop force
history replayed open-loop into N = 2, 4, 6, 8 and into the augmented rope + catenary model);
(3) results.json, time series (npz, 10 ms) and the report with its figures (controller.study.report).
Not RT-safe.
"""
from __future__ import annotations

import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from plant_sim.sim.calibration import PAPER_SENSITIVITY_J_ETA_MAX, nominal_figures, paper_figures
from plant_sim.sim.cases import SENSITIVITY_CASES, case_config
from controller.config import Config
from plant_sim.sim.engine import Plant, replay_forces
from plant_sim.sim.output import RESULTS_SCHEMA, run_entry

from controller.study.matrix import build_matrix

STRATEGIES = ("UC", "OPD", "SMC-MRD", "BLF-MRD", "BLF-MRD-FT")
MRD_STRATEGIES = ("SMC-MRD", "BLF-MRD", "BLF-MRD-FT")
SERIES_PERIOD_S = 0.01
PAPER_GT_PER_KN_S2 = (6.5e-4, 2.05e-2)


def build_strategy(name: str, cfg: Config):
    """Strategy `name` of STRATEGIES (the MRD ones with their own formulation and the paper gains,
    parameters from `controller.law.params`). Not RT-safe."""
    from controller.study.mrd_strategies import make_strategy

    return make_strategy(name, cfg)


def _series(data: dict, every: int, mrd: bool) -> dict:
    keys = ["t", "l", "T1", "T2", "eta", "eta_tilde", "dTd", "xm1", "xm2", "xm1_dot", "xm2_dot", "Fm1", "Fm2", "I1",
            "I2", "y", "stage"]
    if mrd:
        keys += ["Fd_nom", "Fd_a", "e_Fa", "Dmin", "Dmax", "F1_star", "F2_star", "I1_cmd", "I2_cmd", "gT"]
    return {k: np.asarray(data[k])[::every] for k in keys}


def _entry(res, strategy) -> dict:
    extra = {"dt_s": res.dt}
    if hasattr(strategy, "formulation"):
        extra["formulation"] = strategy.formulation
        extra["gain_set"] = strategy.gain_set
        extra["actuator"] = res.indices["actuator"]
    return run_entry(res.indices, **extra)


def job_run(args):
    """One (case, strategy) run: returns ("run", key, RUN entry, series or None, matrix cell)."""
    values, case, name, keep_series, record_every = args
    from controller.study.matrix import matrix_entry, worst_instant
    from controller.study.mrd_strategies import run

    cfg = case_config(values, case)
    plant = Plant.from_config(cfg)
    strategy = build_strategy(name, cfg)
    res = run(plant, strategy, record_every=record_every)
    series = None
    if keep_series:
        every = max(1, int(round(SERIES_PERIOD_S / (res.dt * res.record_every))))
        series = _series(res.data, every, name in MRD_STRATEGIES)
    cell = matrix_entry(res.indices, worst_instant(res.data, cfg["actuator"]["eps_p"]))
    return "run", f"{case}/{name}", _entry(res, strategy), series, cell


def job_matrix(args):
    """One strategy on the nominal case of one disturbance set: ("matrix", set, strategy, cell)."""
    values, set_name, name = args
    _, _, _, _, cell = job_run((values, "nominal", name, False, 5))
    return "matrix", set_name, name, cell


def job_bound(args):
    """The bound of one disturbance set's nominal trip: ("bound", set, bound document)."""
    values, set_name = args
    from controller.study.bound import bound

    return "bound", set_name, bound(Plant.from_config(values))


def job_dt(args):
    """dt halving for one strategy on the nominal case (both runs sampled on the 2 dt grid)."""
    values, name = args
    from controller.study.mrd_strategies import run

    cfg = values
    plant = Plant.from_config(cfg)
    dt = cfg["model"]["dt"]
    a = run(plant, build_strategy(name, cfg), dt=dt, record_every=2).indices
    b = run(plant, build_strategy(name, cfg), dt=dt / 2, record_every=4).indices
    return name, {"J_eta_max": abs(b["J_eta_max"] - a["J_eta_max"]) / abs(b["J_eta_max"]),
                  "J_dT_rms": abs(b["J_dT_rms_kN"] - a["J_dT_rms_kN"]) / abs(b["J_dT_rms_kN"]),
                  "dt_s": dt}


def job_modal(args):
    """Replay the N = 4 BLF-MRD-FT realised force history into N = 2, 4, 6, 8 and the augmented model."""
    values, Ns = args
    from plant_sim.sim.validation import augmented_plant

    from controller.study.mrd_strategies import run

    cfg = values
    dt = cfg["model"]["dt"]
    base = Plant.from_config(cfg, N=4)
    cl = run(base, build_strategy("BLF-MRD-FT", cfg), record_every=1)
    F = np.column_stack([cl["Fm1"][:-1], cl["Fm2"][:-1]])
    keys = ("J_eta_max", "J_dT_rms_kN", "J_dT_max_kN")
    out = {"closed_loop_N4": {k: cl.indices[k] for k in keys}, "replay": {}}
    for N in Ns:
        r = replay_forces(Plant.from_config(cfg, N=N), F, dt, record_every=5)
        out["replay"][f"N{N}"] = {k: r.indices[k] for k in keys}
    ref = out["replay"][f"N{max(Ns)}"]
    out["replay_rel_dev_vs_N8"] = {f"N{N}": max(abs(out["replay"][f"N{N}"][k] - ref[k]) / abs(ref[k]) for k in keys)
                                   for N in Ns if N != max(Ns)}
    aug = replay_forces(augmented_plant(cfg), F, dt, record_every=5)
    red = out["replay"]["N4"]
    out["augmented"] = {"reduced": red, "augmented": {k: aug.indices[k] for k in keys},
                        "rel_dev": {k: abs(red[k] - aug.indices[k]) / abs(aug.indices[k]) for k in keys},
                        "N_augmented": cfg["model"]["N_augmented"]}
    return "modal", out


def _calibration_block(cfg: Config, runs: dict) -> dict:
    paper = paper_figures()
    nom = runs.get("nominal/UC")
    if nom is None:
        return {}
    model = nominal_figures(nom)
    for case in PAPER_SENSITIVITY_J_ETA_MAX:
        r = runs.get(f"{case}/UC")
        if r is not None:
            model[f"J_eta_max@{case}"] = r["J_eta_max"]
    rows = [{"figure": k, "paper": v, "model": model[k], "rel_err": (model[k] - v) / v,
             "fitted": k.startswith("J_eta_max") or k == "Tv_s"} for k, v in paper.items() if k in model]
    d = cfg["disturbance"]
    return {"objective": "eta", "fitted": {"delta_L": d["delta_L"], "kappa": d["kappa"]},
            "fixed": {k: d[k] for k in ("A_w", "lambda_w", "omega_g", "tau_g")}, "figures": rows,
            "note": "paper values: Tables 5, 6, 8 of the paper (UC only); model: this run"}


def _gT_block(runs: dict, N: int) -> dict:
    cases = {}
    for key, r in runs.items():
        case, strat = key.split("/", 1)
        if strat == "BLF-MRD-FT" and "actuator" in r:
            a = r["actuator"]
            cases[case] = {"min": a["gT_min"], "max": a["gT_max"], "sign_constant": a["gT_max"] < 0 or a["gT_min"] > 0}
    if not cases:
        return {}
    mags = [abs(v) for c in cases.values() for v in (c["min"], c["max"])]
    return {"cases": cases, "ours_per_kN_s2": [min(mags) * 1e3, max(mags) * 1e3],
            "paper_per_kN_s2": list(PAPER_GT_PER_KN_S2), "N": N,
            "all_negative": all(c["max"] < 0 for c in cases.values())}


def reproduce(cfg: Config, out: Path, quick: bool = False, jobs: int | None = None, progress=None,
              disturbance_set: str = "config", matrix_configs: dict | None = None, with_bound: bool = False) -> dict:
    """Run the study and write results.json, series/*.npz, report.md and figures/ into `out`.
    `disturbance_set` names the set `cfg` carries (plant_sim.sim.disturbance_sets; recorded in meta);
    `matrix_configs` maps the other disturbance sets of the matrix to their configurations (their nominal
    runs form results.json `matrix` with this set's); `with_bound` adds the bound of every set (minutes)."""
    import os

    from plant_sim.sim.opd import opd_search

    t_start = time.perf_counter()
    jobs = jobs or max(1, os.cpu_count() or 1)
    out = Path(out)
    (out / "series").mkdir(parents=True, exist_ok=True)
    tick = progress or (lambda *_: None)
    # phase 1: OPD damping
    if quick:
        opd = {"cp_opt": None, "cp_used": cfg["opd"]["cp"], "paper_cp": 1.0e4, "evaluated": [],
               "note": "--quick: no search, opd.cp from the configuration"}
    else:
        search_cfg = cfg.with_overrides({"opd.cp_step": max(cfg["opd"]["cp_step"], 100.0)})
        opd = opd_search(search_cfg, jobs=jobs, progress=lambda cp: tick("opd"))
        opd["cp_used"] = opd["cp_opt"]
        opd["paper_cp"] = 1.0e4
        opd["note"] = "search resolution 100 N*s/m in reproduce; hoistctl opd-search goes to opd.cp_step"
    run_cfg = cfg.with_overrides({"opd.cp": float(opd["cp_used"])})
    values = run_cfg  # the validated Config pickles to the workers
    # phase 2: independent runs
    tasks = [(job_run, (values, "nominal", s, True, 1)) for s in STRATEGIES]
    others = {k: c.with_overrides({"opd.cp": float(opd["cp_used"])}) for k, c in (matrix_configs or {}).items()
              if k != disturbance_set}
    tasks += [(job_matrix, (c, k, s)) for k, c in others.items() for s in STRATEGIES]
    if with_bound:
        tasks += [(job_bound, (c, k)) for k, c in [(disturbance_set, values), *others.items()]]
    if not quick:
        for case in SENSITIVITY_CASES:
            for s in ("UC", "BLF-MRD", "BLF-MRD-FT"):
                if case.startswith("I_") and s == "UC":
                    continue  # UC does not depend on Imax
                tasks.append((job_run, (values, case, s, s in ("UC", "BLF-MRD-FT", "BLF-MRD"), 5)))
        tasks += [(job_dt, (values, s)) for s in STRATEGIES]
        tasks.append((job_modal, (values, (2, 4, 6, 8))))
    runs, series, dt_check, modal = {}, {}, {}, {}
    cells = {disturbance_set: {}, **{k: {} for k in others}}
    bounds = {}
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(f, a) for f, a in tasks]
        for fut in futures:
            r = fut.result()
            if r[0] == "run":
                _, key, entry, ser, cell = r
                runs[key] = entry
                if ser is not None:
                    series[key] = ser
                if key.startswith("nominal/"):
                    cells[disturbance_set][key.split("/", 1)[1]] = cell
            elif r[0] == "matrix":
                cells[r[1]][r[2]] = r[3]
            elif r[0] == "bound":
                bounds[r[1]] = r[2]
            elif r[0] == "modal":
                modal = r[1]
            else:
                dt_check[r[0]] = r[1]
            tick("run")
    for key, ser in series.items():
        np.savez_compressed(out / "series" / (key.replace("/", "__") + ".npz"), **ser)
    wall = time.perf_counter() - t_start
    doc = {
        "schema": RESULTS_SCHEMA, "config_hash": run_cfg.hash, "runs": runs,
        "gT": _gT_block(runs, cfg["model"]["N"]), "modal": modal,
        "opd": {k: v for k, v in opd.items()}, "dt_check": dt_check,
        "calibration": _calibration_block(cfg, runs),
        "matrix": build_matrix(cells, bounds if with_bound else None),
        "meta": {"wall_s": wall, "quick": quick, "dt": cfg["model"]["dt"], "N": cfg["model"]["N"], "jobs": jobs,
                 "disturbance": dict(cfg["disturbance"]), "disturbance_set": disturbance_set,
                 "command": "hoistctl reproduce" + (" --quick" if quick else "") + (" --with-bound" if with_bound else "")
                            + ("" if disturbance_set == "paper-fit" else f" --disturbance {disturbance_set}"),
                 "matrix_sets": list(cells),
                 "strategies": {"BLF-MRD": "paper formulation, paper gains (Eq. 58-64)",
                                "SMC-MRD": "paper formulation, paper gains (docs/method.md §7.2)",
                                "BLF-MRD-FT": "ours: feedthrough formulation (docs/control-model.md)",
                                "OPD": f"cp = {opd['cp_used']:g} N*s/m from the search" if not quick else "cp from config",
                                "UC": "springs only"}},
    }
    (out / "results.json").write_text(json.dumps(doc, indent=1) + "\n")
    try:
        from controller.study.report import render_report

        render_report(out)
    except ImportError:  # pragma: no cover - report module missing only in broken installs
        pass
    doc["meta"]["wall_s"] = time.perf_counter() - t_start
    (out / "results.json").write_text(json.dumps(doc, indent=1) + "\n")
    return doc
