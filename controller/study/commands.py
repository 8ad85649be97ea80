"""The `hoistctl` sub-commands of the offline study: `simulate` (one case, one strategy), `opd-search`
(optimised passive damping, docs/method.md §7.3), `calibrate` (fit the disturbance model to the paper's
uncontrolled figures), `reproduce` (the complete numerical study with report and figures), `study`
(additional studies) and `validate-model` (the plant model against independent references).
Each handler imports the simulator, rich and matplotlib when it is called. Not RT-safe.
"""
from __future__ import annotations

import json
from pathlib import Path

from controller.commands import (add_command, add_config_arg, add_direction_arg, add_disturbance_arg,
                                 add_plant_config_arg, config_ids, help_for, fail, load_config_args, load_configs_args)


def cmd_simulate(args) -> int:
    """`hoistctl simulate`: one case with one strategy; the indices, optionally results.json, CSV and plots."""
    from controller.study.reproduce import build_strategy
    from controller.study.mrd_strategies import run
    from plant_sim.sim.engine import Plant
    from plant_sim.sim.output import plot_run, run_entry, write_results, write_timeseries_csv

    cfg, plant_cfg = load_configs_args(args)
    strategy = build_strategy(args.strategy, cfg)
    if args.control_rate is not None:
        if not hasattr(strategy, "control_rate_hz"):
            return fail(f"--control-rate applies to the MRD strategies, not {args.strategy}")
        strategy.control_rate_hz = args.control_rate
    plant = Plant.from_config(plant_cfg)
    result = run(plant, strategy)
    ids = config_ids(cfg, plant_cfg, args)
    key = f"{args.case}/{strategy.name}"
    extra = {"dt_s": result.dt, "modes": plant.N, "direction": plant.profile.direction_text}
    if "actuator" in result.indices:
        extra.update(formulation=strategy.formulation, gain_set=strategy.gain_set, actuator=result.indices["actuator"])
    entry = run_entry(result.indices, **extra)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_results(out / "results.json", cfg.hash, {key: entry}, direction=plant.profile.direction_text,
                      plant_config=ids["plant_config"], plant_config_hash=ids["plant_config_hash"])
        every = max(1, int(round(args.csv_period / result.dt / result.record_every)))
        write_timeseries_csv(out / f"timeseries_{args.case}_{strategy.name}.csv", result.data, every=every)
        plot_run(out / f"plots_{args.case}_{strategy.name}", result.data, plant.eta_max, key, plant.profile)
    if args.json:
        print(json.dumps({**entry, **ids}))
    else:
        ind = result.indices
        print(f"{key} ({plant.profile.direction_text}): J_eta_max = {ind['J_eta_max']:.4f}  Ms = {ind['Ms']:+.4f}  Tv = {ind['Tv_s']:.2f} s  "
              f"J_eta_tilde_rms = {ind['J_eta_tilde_rms']:.4f}  J_dT_max = {ind['J_dT_max_kN']:.2f} kN  "
              f"J_dT_rms = {ind['J_dT_rms_kN']:.2f} kN  ({result.wall_s:.2f} s wall, N = {plant.N}, dt = {result.dt:g} s)")
        for stage, v in ind["stages"].items():
            print(f"  {stage:13s} J_dT_max = {v['J_dT_max_kN']:7.3f} kN  J_dT_rms = {v['J_dT_rms_kN']:7.3f} kN")
        if args.out:
            print(f"wrote {Path(args.out) / 'results.json'}, time series CSV and plots")
    return 0


def cmd_opd_search(args) -> int:
    """`hoistctl opd-search`: the passive-damping search; writes opd.json and its plot."""
    from controller.progress import progress
    from plant_sim.sim.opd import opd_search, write_opd

    cfg = load_config_args(args)
    with progress("opd-search") as board:
        # no total: the coarse-to-fine search picks each level's points from the previous level's optimum
        tick = board.add("simulations")
        result = opd_search(cfg, jobs=args.jobs, progress=tick)
    out = Path(args.out)
    j, png = write_opd(result, out)
    print(f"cp_opt = {result['cp_opt']:.0f} N*s/m (J_OPD = {result['J_opd_opt']:.4f}, J_eta_max = "
          f"{result['J_eta_max_opt']:.4f}, J_dT_rms = {result['J_dT_rms_kN_opt']:.3f} kN) from "
          f"{result['n_simulations']} simulations; paper: 1.0e4 N*s/m")
    print(f"wrote {j} and {png}")
    return 0


def cmd_calibrate(args) -> int:
    """`hoistctl calibrate`: the disturbance fit and its figures (table or JSON, optionally calibration.json)."""
    from rich.console import Console
    from rich.table import Table

    from controller.progress import progress
    from plant_sim.sim.calibration import CASES, build_bases, calibrate_report

    cfg = load_config_args(args)
    if args.objective == "dT":
        report = _calibrate_dt(cfg, args)
    else:
        with progress("calibrate") as board:
            tick = board.add("basis simulations", total=len(CASES))
            bases = build_bases(cfg, record_every=args.record_every, progress=tick, jobs=args.jobs)
        report = calibrate_report(cfg, bases, verify=not args.no_verify, objective=args.objective)
    if args.json:
        print(json.dumps(report))
    else:
        con = Console()
        t = Table(title="Uncontrolled calibration figures (docs/method.md §9.1): paper vs model")
        for col in ("figure", "paper", "model", "rel. error", "fitted"):
            t.add_column(col, justify="right" if col != "figure" else "left")
        for row in report["figures"]:
            t.add_row(row["figure"], f"{row['paper']:.4g}", f"{row['model']:.4g}", f"{row['rel_err'] * 100:+.1f}%",
                      "yes" if row["fitted"] else "no (prediction)")
        con.print(t)
        con.print("fitted: " + ", ".join(f"{k} = {v:.6g}" for k, v in report["fitted"].items())
                  + "; fixed: " + ", ".join(f"{k} = {v:g}" for k, v in report["fixed"].items()))
        if "creep_bound" in report:
            cb = report["creep_bound"]
            con.print(f"creep bound |delta_L| <= {cb['delta_L_max']:.4g} ({cb['P_c_kN']:g} kN over "
                      f"{cb['dTd_per_delta_L_kN'] * 1e-3:.4g} kN per 1e-3 of delta_L, at t <= {cb['t_eval_s']:.2f} s); "
                      f"within +/-10%: "
                      f"{report['within_tolerance']}")
        con.print(f"objective: {report['objective']}; RMS log-residual {report['rms_log_residual']:.3f}; superposition check vs direct simulation: "
                  f"{report.get('superposition_rel_err', float('nan')):.2e}")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "calibration.json").write_text(json.dumps(report, indent=2) + "\n")
    return 0


def _calibrate_dt(cfg, args) -> dict:
    """The Table-6 fit of `calibrate --objective dT` (plant_sim.sim.calibration_dt). Not RT-safe."""
    from controller.progress import progress
    from plant_sim.sim.calibration_dt import OMEGA_GRID, TAU_GRID, DTBasis, fit_dt, verify_dt

    with progress("calibrate") as board:
        tick = board.add("basis simulations", total=2 + 3 * len(OMEGA_GRID) * len(TAU_GRID))
        basis = DTBasis(cfg, record_every=args.record_every, progress=lambda *_: tick())
    report = fit_dt(basis)
    if not args.no_verify:
        report["superposition_rel_err"] = verify_dt(cfg, report)
    return report


def cmd_reproduce(args) -> int:
    """`hoistctl reproduce`: the complete study; writes results.json, report.md and the figures."""
    import argparse

    from controller.progress import progress
    from controller.study.matrix import MATRIX_SETS
    from controller.study.reproduce import reproduce

    from plant_sim.sim.disturbance_sets import DISTURBANCE_SETS

    sets = [n for n in args.matrix_sets.split(",") if n] if args.matrix_sets is not None else list(MATRIX_SETS)
    bad = [n for n in sets if n not in DISTURBANCE_SETS]
    if bad:
        return fail(f"--matrix-sets {args.matrix_sets!r}: unknown set {bad[0]!r}; allowed a comma list of "
                    f"{', '.join(DISTURBANCE_SETS)}")
    cfg = load_config_args(args)
    matrix_configs = {name: load_config_args(argparse.Namespace(**{**vars(args), "disturbance": name}))
                      for name in sets if name != args.disturbance}
    with progress("reproduce") as board:
        ticks = {}

        def tick(kind):
            # each phase is timed from the end of the previous one, so the run phase's ETA leaves out the search
            if kind not in ticks:
                ticks[kind] = (board.add("OPD search simulations") if kind == "opd"
                               else board.add("runs", total=_reproduce_runs(args.quick, len(matrix_configs),
                                                                            args.with_bound),
                                              start=board.last_tick_t))
            ticks[kind]()

        doc = reproduce(cfg, Path(args.out), quick=args.quick, jobs=args.jobs, progress=tick,
                        disturbance_set=args.disturbance, matrix_configs=matrix_configs, with_bound=args.with_bound)
    print(f"wrote {Path(args.out) / 'results.json'}, {Path(args.out) / 'report.md'} and figures "
          f"({doc['meta']['wall_s']:.0f} s)")
    for key in sorted(k for k in doc["runs"] if k.startswith("nominal/")):
        r = doc["runs"][key]
        act = r.get("actuator")
        rp = f"  Rp = {act['Rp_pct']:.1f}%" if act else ""
        print(f"  {key:22s} J_eta_max = {r['J_eta_max']:.4f}  Ms = {r['Ms']:+.4f}  Tv = {r['Tv_s']:.2f} s{rp}")
    _print_matrix(doc["matrix"])
    return 0


def _print_matrix(matrix: dict) -> None:
    """The disturbance-set x strategy matrix: J_eta_max per cell, the bound when computed, who ties."""
    for name, m in matrix.items():
        cells = "  ".join(f"{s} {c['J_eta_max']:.4f}{'*' if c['worst'].get('actuator_bound') else ''}"
                          for s, c in m["runs"].items())
        b = m.get("bound")
        bound = f"  bound {b['J_eta_max_bound']:.4f}" if b else ""
        ties = "; ".join(" = ".join(g) for g in m["summary"]["ties"])
        print(f"  {name:13s} {cells}{bound}" + (f"  (tie: {ties})" if ties else ""))
    print("  (* actuator-bound at the worst instant)")


def _reproduce_runs(quick: bool, matrix_sets: int = 0, with_bound: bool = False) -> int:
    """How many independent runs `reproduce` submits (its phase 2 task list): the nominal comparison, every
    strategy on the other matrix sets, their bounds with --with-bound, and without --quick every
    sensitivity case (UC left out of the Imax cases), the dt check of every strategy and the modal
    convergence. Not RT-safe."""
    from controller.study.reproduce import SENSITIVITY_CASES, STRATEGIES

    n = len(STRATEGIES) * (1 + matrix_sets) + ((1 + matrix_sets) if with_bound else 0)
    if quick:
        return n
    return n + sum(2 if c.startswith("I_") else 3 for c in SENSITIVITY_CASES) + len(STRATEGIES) + 1


def cmd_study(args) -> int:
    """`hoistctl study output-feedback`: full state vs observer; writes output_feedback.json."""
    from controller.study.studies import output_feedback_study

    cfg, plant_cfg = load_configs_args(args)
    doc = output_feedback_study(cfg, Path(args.out), cases=None if args.all_cases else ("nominal",), jobs=args.jobs,
                                disturbance_set=args.disturbance, plant_cfg=plant_cfg,
                                plant_config=getattr(args, "plant_config", None))
    if args.json:
        print(json.dumps(doc))
    else:
        for key, r in doc["runs"].items():
            est = r.get("estimation")
            e = f"  xm_dot err {est['xm_dot_rms_m_s'] * 1e3:.1f} mm/s  NIS {est['nis_mean']:.2f}" if est else ""
            print(f"{key:40s} ({doc['direction']}) J_eta_max = {r['J_eta_max']:.4f}  Ms = {r['Ms']:+.4f}  Tv = {r['Tv_s']:.2f} s{e}")
        print(f"wrote {Path(args.out) / 'output_feedback.json'}")
    return 0


def cmd_validate_model(args) -> int:
    """`hoistctl validate-model`: the measured figures of the plant-model checks."""
    from plant_sim.sim.validation import validate_model

    cfg = load_config_args(args)
    report = validate_model(cfg, quick=not args.full)
    if args.json:
        print(json.dumps(report))
    else:
        for k, v in report.items():
            print(f"{k}: {v}")
    return 0


def add_simulate(sub) -> None:
    """Register `hoistctl simulate`."""
    s = add_command(sub, "simulate", cmd_simulate, "simulate one case with one strategy", disturbance="config",
                    plant_config=True, **help_for("simulate"))
    s.add_argument("--case", default="nominal", help="nominal or a sensitivity level like e_0.04, m_30000, a_0.80, v_9, I_0.6")
    s.add_argument("--strategy", default="UC", choices=["UC", "OPD", "SMC-MRD", "BLF-MRD", "BLF-MRD-FT"],
                   help="UC, OPD, SMC-MRD, BLF-MRD (paper formulation) or BLF-MRD-FT (feedthrough formulation)")
    s.add_argument("--control-rate", type=float, default=None,
                   help="MRD strategies: control rate [Hz] with zero-order hold (default: every integration step)")
    s.add_argument("--dt", type=float, default=None, help="RK4 step [s] (default from config: 2e-4)")
    s.add_argument("--modes", type=int, default=None, help="Galerkin modes per rope (default from config: 4)")
    add_direction_arg(s)
    s.add_argument("--out", default=None, help="directory for results.json, time-series CSV and PNG plots")
    s.add_argument("--csv-period", type=float, default=0.01, help="sample period of the CSV [s] (default 0.01)")
    s.add_argument("--json", action="store_true", help="print the run's indices as one JSON object")


def add_opd_search(sub) -> None:
    """Register `hoistctl opd-search`."""
    o = add_command(sub, "opd-search", cmd_opd_search,
                    "optimised passive damping search (docs/method.md §7.3)", disturbance="config", **help_for("opd-search"))
    o.add_argument("--out", default="out/opd", help="output directory (opd.json, opd_search.png)")
    o.add_argument("--jobs", type=int, default=2, help="parallel simulations (default 2)")


def add_calibrate(sub) -> None:
    """Register `hoistctl calibrate`."""
    c = add_command(sub, "calibrate", cmd_calibrate, "fit the disturbance model to the paper's uncontrolled figures",
                    **help_for("calibrate"))
    c.add_argument("--out", default=None, help="directory for calibration.json")
    c.add_argument("--record-every", type=int, default=5, help="record every k-th step for the fit (default 5 = 1 ms)")
    c.add_argument("--no-verify", action="store_true", help="skip re-simulating the optimum")
    c.add_argument("--objective", default="eta", choices=["all", "eta", "dT"],
                   help="eta: fit the imbalance figures (J_eta_max of every case, Tv), the dTd figures are "
                        "predictions (default, gives config/hoist.toml); all: every figure weighs equally; "
                        "dT: the guide transients to Table 6's six stage-wise dT figures, creep bounded by the "
                        "constant-speed stage (gives paper-fit-dT)")
    c.add_argument("--jobs", type=int, default=2, help="parallel basis simulations (default 2)")
    c.add_argument("--json", action="store_true", help="print the report as JSON")


def add_reproduce(sub) -> None:
    """Register `hoistctl reproduce`."""
    r = add_command(sub, "reproduce", cmd_reproduce,
                    "the complete numerical study (docs/method.md §9) with report and figures",
                    disturbance="paper-fit", **help_for("reproduce"))
    r.add_argument("--out", default="out/reproduce", help="output directory (default out/reproduce)")
    r.add_argument("--quick", action="store_true", help="nominal comparison only (smoke test, 5 runs: took 62-87 s on a 2-core "
                                                           "machine, 245 s while compiling the numba cache)")
    r.add_argument("--jobs", type=int, default=None, help="parallel simulations (default: all cores)")
    r.add_argument("--matrix-sets", default=None,
                   help="comma list of the disturbance sets of the matrix (default config,paper-fit,paper-fit-dT,"
                        "no-creep; the --disturbance set is always in it)")
    r.add_argument("--with-bound", action="store_true",
                   help="also compute the bound of every disturbance set of the matrix (hoistctl bound; minutes each)")


def add_study(sub) -> None:
    """Register `hoistctl study`."""
    st = sub.add_parser("study", help="additional studies", **help_for("study"))
    add_disturbance_arg(st)
    st.add_argument("name", choices=["output-feedback"], help="output-feedback: full state vs observer at 500 Hz")
    add_config_arg(st)
    add_direction_arg(st)
    add_plant_config_arg(st)
    st.add_argument("--out", default="out/study", help="output directory")
    st.add_argument("--all-cases", action="store_true", help="nominal and all 15 sensitivity cases (default: nominal)")
    st.add_argument("--jobs", type=int, default=None)
    st.add_argument("--json", action="store_true")
    st.set_defaults(func=cmd_study)


def add_validate_model(sub) -> None:
    """Register `hoistctl validate-model`."""
    v = add_command(sub, "validate-model", cmd_validate_model, "prove the plant model against independent references",
                    **help_for("validate-model"))
    v.add_argument("--json", action="store_true", help="print one JSON object with the measured figures")
    v.add_argument("--full", action="store_true", help="longer FD segment and finer references")
    add_direction_arg(v)
