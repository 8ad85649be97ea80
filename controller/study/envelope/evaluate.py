"""One run of the envelope: the controller's and the plant's configurations of a point, one closed-loop
simulation, one flat record (the columns of the Parquet table). Runs inside a Dask worker. Not RT-safe.

An MRD strategy runs with the sweep's feedback: "observer" is the service's path (plant -> delayed, noisy
load cells, displacement and current sensors -> Kalman observer -> law, `simulate_output_feedback`, the
same run as `hoistctl study output-feedback`), its sensor-noise draw seeded by the point's seed, so a
point reproduces from its record alone; "full-state" is the paper's closed loop on the plant's state.
"""
from __future__ import annotations

import math
import time

import numpy as np

from plant_sim.config import ConfigError
from controller.study.envelope.spec import EnvelopeSpec

STAGES = ("acceleration", "constant", "deceleration")
#: record columns besides the factor columns (f_<name>)
INDEX_COLUMNS = ("J_eta_max", "Ms", "Tv_s", "J_eta_tilde_rms", "J_dT_max_kN", "J_dT_rms_kN")


def point_overrides(spec: EnvelopeSpec, values: dict, ctrl_values: dict, plant_values: dict) -> tuple[dict, dict]:
    """The (controller, plant) config overrides of a point: [fixed] first, then every factor. A factor on
    side "both" sets both configurations, one on side "plant" only the plant's; a "scale" factor multiplies
    the configured value of each of its keys, an "add:<key>" factor sets them to the value plus the
    configured <key> (payload: ms = mass_kg + payload). Not RT-safe."""
    ctrl, plant = {}, {}
    for key, value in spec.fixed.items():
        if key.startswith("plant."):
            plant[key.removeprefix("plant.")] = value
        else:
            ctrl[key] = plant[key] = value
    for f in spec.factors:
        v = values[f.name]
        for key in f.keys:
            section, name = key.split(".", 1)
            if f.mode == "scale":
                plant[key] = plant_values[section][name] * v
                if f.side == "both":
                    ctrl[key] = ctrl_values[section][name] * v
            elif f.mode.startswith("add:"):
                bs, bk = f.mode.removeprefix("add:").split(".", 1)
                plant[key] = plant_values[bs][bk] + v
                if f.side == "both":
                    ctrl[key] = ctrl_values[bs][bk] + v
            else:
                plant[key] = v
                if f.side == "both":
                    ctrl[key] = v
    return ctrl, plant


def _worst_instant(data: dict, eta_max: float, eps_p: float) -> tuple[float, str, bool | None]:
    """Time [s] and stage of max |eta|, and whether the differential demand lay outside the attainable set
    there (projection active, |e_Fa| > eps_p: the dampers, not the law, set the force; None without an
    MRD law)."""
    k = int(np.argmax(np.abs(data["eta"])))
    stage = STAGES[int(data["stage"][k])]
    bound = bool(abs(data["e_Fa"][k]) > eps_p) if "e_Fa" in data else None
    return float(data["t"][k]), stage, bound


def _output_feedback(plant, strategy, cfg, seed: int):
    """The service's loop on this point: the controller's [service], [sensors] and [observer] settings, the
    sensor noise drawn from `seed` (the point's, not the configuration's sensors.seed)."""
    from controller.study.closed_loop import simulate_output_feedback
    from controller.study.studies import observer_options

    opts = observer_options(cfg)
    opts["seed"] = seed
    return simulate_output_feedback(plant, strategy, **opts)


def evaluate_run(run, spec: EnvelopeSpec, ctrl_values: dict, plant_values: dict) -> dict:
    """Simulate one run and return its record: the run's identity and factor values, the indices, the
    stage-wise dT figures, the worst instant and whether it was actuator-bound, the wall time, and an
    `error` text (empty when the run completed; a point whose configuration is infeasible is recorded with
    the error, its figures NaN). Not RT-safe."""
    from controller.config import from_values
    from controller.study.mrd_strategies import MRDStrategy, run as simulate
    from controller.study.reproduce import build_strategy
    from plant_sim.sim.disturbance_sets import with_disturbance_set
    from plant_sim.sim.engine import Plant

    rec = {"run_id": run.run_id, "point_id": run.point_id, "index": run.index, "strategy": run.strategy,
           "seed": run.seed, "disturbance": spec.disturbance, "feedback": spec.feedback}
    rec.update({f"f_{k}": v for k, v in run.values.items()})
    t0 = time.perf_counter()
    try:
        ctrl_over, plant_over = point_overrides(spec, run.values, ctrl_values, plant_values)
        cfg = with_disturbance_set(from_values(ctrl_values), spec.disturbance).with_overrides(ctrl_over)
        pcfg = with_disturbance_set(from_values(plant_values), spec.disturbance).with_overrides(plant_over)
        plant = Plant.from_config(pcfg)
        strategy = build_strategy(run.strategy, cfg)
        if spec.feedback == "observer" and isinstance(strategy, MRDStrategy):
            res = _output_feedback(plant, strategy, cfg, run.seed)
        else:
            res = simulate(plant, strategy)
    except (ConfigError, ValueError) as exc:
        rec.update({k: math.nan for k in INDEX_COLUMNS})
        rec.update({f"dT_{m}_kN_{s}": math.nan for s in STAGES for m in ("max", "rms")})
        rec.update(worst_t_s=math.nan, worst_stage="", actuator_bound=None, demand_outside_pct=math.nan,
                   wall_s=time.perf_counter() - t0, error=f"{exc.__class__.__name__}: {exc}"[:500])
        return rec
    ind = res.indices
    rec.update({k: float(ind[k]) for k in INDEX_COLUMNS})
    for s in STAGES:
        rec[f"dT_max_kN_{s}"] = float(ind["stages"][s]["J_dT_max_kN"])
        rec[f"dT_rms_kN_{s}"] = float(ind["stages"][s]["J_dT_rms_kN"])
    t_w, stage_w, bound = _worst_instant(res.data, plant.eta_max, cfg["actuator"]["eps_p"])
    act = ind.get("actuator")
    rec.update(worst_t_s=t_w, worst_stage=stage_w, actuator_bound=bound,
               demand_outside_pct=float(act["Rp_pct"]) if act else math.nan,
               wall_s=time.perf_counter() - t0, error="")
    return rec
