"""Additional studies: output feedback (docs/observer.md) — BLF-MRD-FT with full state vs with the Kalman
observer at the configured control rate, load-cell noise, delays. Not RT-safe."""
from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from plant_sim.sim.cases import SENSITIVITY_CASES, case_config
from controller.config import Config
from plant_sim.sim.engine import Plant
from plant_sim.sim.output import run_entry


def observer_options(cfg: Config) -> dict:
    """simulate_output_feedback keyword arguments from the [service], [sensors] and [observer] sections."""
    s, o = cfg["sensors"], cfg["observer"]
    return dict(control_rate_hz=cfg["service"]["control_rate_hz"], delay_in_s=s["delay_in"],
                delay_out_s=s["delay_out"], load_cell_fs_N=s["load_cell_fs"], load_cell_noise_fs=s["load_cell_noise_fs"],
                disp_noise_m=s["disp_noise"], current_noise_A=s["current_noise"], seed=s["seed"],
                observer_tuning={k: o[k] for k in ("q_acc", "q_d", "q_db", "q_F")})


def _job(args):
    values, plant_values, case, mode = args
    from controller.study.closed_loop import simulate_output_feedback
    from controller.study.reproduce import build_strategy
    from controller.study.mrd_strategies import run

    cfg = case_config(values, case)
    plant = Plant.from_config(case_config(plant_values, case))
    s = build_strategy("BLF-MRD-FT", cfg)
    if mode == "full":
        res = run(plant, s, record_every=5)
        extra = {}
    else:
        res = simulate_output_feedback(plant, s, **observer_options(cfg))
        extra = {"estimation": res.indices["estimation"], "output_feedback": res.indices["output_feedback"]}
    return f"{case}/BLF-MRD-FT/{mode}", run_entry(res.indices, actuator=res.indices["actuator"], **extra)


def output_feedback_study(cfg: Config, out: Path, cases=None, jobs=None, disturbance_set: str = "config",
                          plant_cfg: Config | None = None, plant_config: str | None = None) -> dict:
    """BLF-MRD-FT with full state and with the observer, per case, against the plant of `plant_cfg`
    (default: `cfg`, the controller's; `plant_config` is its file, recorded in the document). The
    measurement noise and delays are the controller's [sensors] (the observer's noise model is the
    simulated noise). Writes output_feedback.json. Not RT-safe."""
    import os

    plant_cfg = cfg if plant_cfg is None else plant_cfg
    cases = ("nominal",) + SENSITIVITY_CASES if cases is None else tuple(cases)
    tasks = [(cfg, plant_cfg, c, m) for c in cases for m in ("full", "observer")]
    with ProcessPoolExecutor(max_workers=jobs or os.cpu_count() or 1) as pool:
        runs = dict(pool.map(_job, tasks))
    shrink = {}
    for c in cases:
        a, b = runs[f"{c}/BLF-MRD-FT/full"], runs[f"{c}/BLF-MRD-FT/observer"]
        shrink[c] = {"Ms_full": a["Ms"], "Ms_observer": b["Ms"], "margin_shrink": a["Ms"] - b["Ms"],
                     "Tv_full_s": a["Tv_s"], "Tv_observer_s": b["Tv_s"]}
    doc = {"schema": "hoist-results/1", "config_hash": cfg.hash, "direction": cfg["profile"]["direction"],
           "plant_config": plant_config, "plant_config_hash": plant_cfg.hash, "runs": runs, "margin": shrink,
           "settings": observer_options(cfg), "disturbance_set": disturbance_set,
           "disturbance": dict(plant_cfg["disturbance"])}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "output_feedback.json").write_text(json.dumps(doc, indent=1) + "\n")
    return doc
