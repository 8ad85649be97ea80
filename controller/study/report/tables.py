"""The sections of report.md, one function each: every `sec_*` appends its markdown lines (heading,
table, notes) to `lines`, or a one-line note when its block of results.json is missing or empty.
Not RT-safe (offline rendering)."""
from __future__ import annotations

import json

from controller.study.report.format import as_dict, cell, fmt, isnum, md_table, pair, pct, skip_note
from controller.study.report.runs import (CASE_RE, FACTORS, MRD_STRATEGIES, SCHEMA, SENSITIVITY_CASES, STAGES,
                                          STRATEGIES, STRATEGY_DESC, case_level, mode_no, run_order, split_key,
                                          strategy_order)


def sec_header(lines, doc, meta, out_dir):
    """Title, provenance statement, run table and the disturbance set."""
    lines += ["# Double-rope mine hoist: tension-balancing study - reproduction report", ""]
    lines += ["**Provenance.** Every number in this report was computed by this project's implementation "
              "(\"ours\"), except the values explicitly marked **paper (published)**: the `paper` column of "
              "the calibration table, the paper's gT range and the paper's passive damping cp. "
              "SMC-MRD and BLF-MRD use the paper's (relative-degree-two) formulation and gains as implemented "
              "here; **BLF-MRD-FT is our feedthrough formulation** (docs/control-model.md), not the paper's "
              "method.", ""]
    rows = [
        ("command", f"`{meta.get('command', 'n/a')}`"),
        ("wall time [s]", fmt(meta.get("wall_s"), ".1f")),
        ("quick run", fmt(meta.get("quick")) if "quick" in meta else "n/a"),
        ("configuration hash", f"`{doc.get('config_hash', 'n/a')}`"),
        ("results schema", f"`{doc.get('schema', 'n/a')}`"
         + ("" if doc.get("schema") == SCHEMA else f" (expected `{SCHEMA}`)")),
        ("integration step dt [s]", fmt(meta.get("dt"))),
        ("modes per rope N", fmt(meta.get("N"), "g")),
        ("output directory", f"`{out_dir}`"),
    ]
    lines += ["## Run", ""] + md_table(("item", "value"), rows)
    dist = as_dict(meta.get("disturbance"))
    lines += ["### Disturbance set (docs/disturbance-model.md)", ""]
    if meta.get("disturbance_set"):
        lines += [f"Named set: `{cell(str(meta['disturbance_set']))}` (`hoistctl reproduce --disturbance`).", ""]
    if dist:
        lines += md_table(("parameter", "value (SI)"),
                        [(f"`{k}`", fmt(v) if isnum(v) else cell(json.dumps(v))) for k, v in dist.items()])
    else:
        skip_note(lines, "no `meta.disturbance` in results.json")


def sec_calibration(lines, cal):
    """Calibration figures, paper (published) vs model (ours), and the fitted parameters."""
    lines += ["## Calibration figures (uncontrolled case)", ""]
    figs = [f for f in (cal.get("figures") or []) if isinstance(f, dict)]
    if not figs:
        skip_note(lines, "no `calibration` block in results.json")
        return
    lines += ["Column `paper` = **paper (published)** values (Tables 5, 6, 8); `model` = ours (this run). "
              "Rows marked fitted were used by the disturbance fit; the others are predictions.", ""]
    if cal.get("objective"):
        lines += [f"Objective: `{cell(cal['objective'])}`.", ""]
    rows = [(cell(f.get("figure", "?")), fmt(f.get("paper")), fmt(f.get("model")), pct(f.get("rel_err")),
             fmt(f.get("fitted")) if "fitted" in f else "n/a") for f in figs]
    lines += md_table(("figure", "paper (published)", "model (ours)", "rel. error", "fitted"), rows)
    fitted = as_dict(cal.get("fitted"))
    if fitted:
        lines += ["Fitted disturbance parameters (ours): "
                  + ", ".join(f"`{k}` = {fmt(v)}" for k, v in fitted.items()) + ".", ""]


def sec_nominal(lines, runs, meta, labels, nominal):
    """Nominal comparison table of every strategy, with the strategy descriptions."""
    lines += ["## Nominal comparison (ours)", ""]
    if not nominal:
        skip_note(lines, "no nominal runs in results.json")
        return
    descs = as_dict(meta.get("strategies"))
    rows = []
    for s in nominal:
        r = as_dict(runs[f"nominal/{s}"])
        form = r.get("formulation")
        form_txt = {"paper": "paper", "feedthrough": "feedthrough (ours)"}.get(form, fmt(form) if form else "-")
        rows.append((labels[s], form_txt, cell(r.get("gain_set", "-")),
                     fmt(r.get("J_eta_max")), fmt(r.get("Ms"), "+.4f"), fmt(r.get("Tv_s"), ".3g"),
                     fmt(r.get("J_eta_tilde_rms")), fmt(r.get("J_dT_max_kN")), fmt(r.get("J_dT_rms_kN")),
                     fmt(r.get("wall_s"), ".2f")))
    lines += md_table(("strategy", "formulation", "gain set", "J_eta_max [-]", "Ms [-]", "Tv [s]",
                     "J_eta_tilde_rms [-]", "J_dT_max [kN]", "J_dT_rms [kN]", "wall [s]"), rows)
    d = [f"* {s}: {cell(descs.get(s, STRATEGY_DESC.get(s, '')))}" for s in nominal
         if descs.get(s) or STRATEGY_DESC.get(s)]
    if d:
        lines += d + [""]


def sec_stages(lines, runs, nominal, labels):
    """Stage-wise J_dT_max / J_dT_rms and the reduction rates R_J against the nominal UC run."""
    lines += ["## Stage-wise dynamic tension difference (ours)", ""]
    if not nominal:
        skip_note(lines, "no nominal runs")
        return
    uc = as_dict(runs.get("nominal/UC"))
    if not uc:
        lines += ["_No nominal UC run: reduction rates R_J are not available._", ""]
    else:
        lines += ["R_J = (J_UC - J_C)/J_UC x 100 % against the nominal UC run (positive = reduction).", ""]

    def red(j_c, j_uc):
        if isnum(j_c) and isnum(j_uc) and float(j_uc) != 0.0:
            return f"{100.0 * (float(j_uc) - float(j_c)) / float(j_uc):+.1f}%"
        return "n/a"

    rows = []
    for s in nominal:
        r = as_dict(runs[f"nominal/{s}"])
        st = as_dict(r.get("stages"))
        for stage in STAGES + ("whole cycle",):
            if stage == "whole cycle":
                m, q = r.get("J_dT_max_kN"), r.get("J_dT_rms_kN")
                mu, qu = uc.get("J_dT_max_kN"), uc.get("J_dT_rms_kN")
            else:
                m, q = as_dict(st.get(stage)).get("J_dT_max_kN"), as_dict(st.get(stage)).get("J_dT_rms_kN")
                us = as_dict(as_dict(uc.get("stages")).get(stage))
                mu, qu = us.get("J_dT_max_kN"), us.get("J_dT_rms_kN")
            rows.append((labels[s], stage, fmt(m), red(m, mu) if s != "UC" else "-", fmt(q),
                         red(q, qu) if s != "UC" else "-"))
    lines += md_table(("strategy", "stage", "J_dT_max [kN]", "R_J max", "J_dT_rms [kN]", "R_J rms"), rows)


def sec_actuator(lines, runs, labels):
    """Projection, current, force and guard indices of every run with an actuator block."""
    lines += ["## Actuator and feasibility indices of the MRD runs (ours)", ""]
    keys = [k for k in run_order(runs) if as_dict(as_dict(runs[k]).get("actuator"))]
    if not keys:
        skip_note(lines, "no run carries an `actuator` block")
        return
    lines += ["Per damper values are given as damper 1 / damper 2. Rp: share of time the projection is "
              "active; Ms,p: smallest margin while it is active (n/a = never active).", ""]
    rows1, rows2 = [], []
    for k in keys:
        a = as_dict(runs[k]["actuator"])
        case, s = split_key(k)
        name = f"{case} / {labels.get(s, s)}"
        rows1.append((name, fmt(a.get("Rp_pct"), ".3g"), fmt(a.get("Ms_p"), "+.4f"), pair(a.get("I_max_A")),
                      pair(a.get("I_rms_A")), pair(a.get("I_rmse_A")), pair(a.get("sat_pct"))))
        rows2.append((name, fmt(a.get("proj_peak_kN"), ".3g"), fmt(a.get("proj_rms_kN"), ".3g"),
                      fmt(a.get("dF_err_peak_kN"), ".3g"), fmt(a.get("dF_rmse_kN"), ".3g"),
                      fmt(a.get("Fd_nom_peak_kN"), ".3g"), fmt(a.get("barrier_guard_pct"), ".3g"),
                      fmt(a.get("demand_cap_pct"), ".3g"), fmt(a.get("empty_set_pct"), ".3g"),
                      f"{fmt(a.get('gT_min'), '.3e')} .. {fmt(a.get('gT_max'), '.3e')}"))
    lines += ["### Projection and currents", ""]
    lines += md_table(("run", "Rp [%]", "Ms,p [-]", "I_max [A]", "I_rms [A]", "I_rmse [A]", "saturation [%]"), rows1)
    lines += ["### Forces and guards", ""]
    lines += md_table(("run", "projection peak [kN]", "projection RMS [kN]", "dF error peak [kN]",
                     "dF RMSE [kN]", "Fd_nom peak [kN]", "barrier guard [%]", "demand cap [%]",
                     "empty set [%]", "gT range [1/(N s^2)]"), rows2)


def sec_gT(lines, gT):
    """gT range per case in both units, and ours vs the paper's published range."""
    lines += ["## Control gain gT over the operating envelope (Table 3 analogue)", ""]
    cases = as_dict(gT.get("cases"))
    if not cases:
        skip_note(lines, "no `gT` block in results.json")
        return
    lines += ["gT recorded along each run of the model used by the controller (ours); "
              "1/(kN s^2) = 1e3 x 1/(N s^2)." + (f" Modes per rope N = {gT['N']}." if "N" in gT else ""), ""]
    order = (["nominal"] if "nominal" in cases else []) + [c for c in SENSITIVITY_CASES if c in cases] + \
        sorted(c for c in cases if c != "nominal" and c not in SENSITIVITY_CASES)
    rows = []
    for c in order:
        e = as_dict(cases[c])
        mn, mx = e.get("min"), e.get("max")
        rows.append((c, fmt(mn, ".4e"), fmt(mx, ".4e"),
                     fmt(1e3 * float(mn), ".4e") if isnum(mn) else "n/a",
                     fmt(1e3 * float(mx), ".4e") if isnum(mx) else "n/a", fmt(e.get("sign_constant"))))
    lines += md_table(("case", "gT min [1/(N s^2)]", "gT max [1/(N s^2)]", "gT min [1/(kN s^2)]",
                     "gT max [1/(kN s^2)]", "sign constant"), rows)
    ours, paper = gT.get("ours_per_kN_s2"), gT.get("paper_per_kN_s2")
    lines += md_table(("|gT| range [1/(kN s^2)]", "min", "max"),
                    [("ours", *(fmt(x, ".3e") for x in (ours or [None, None])[:2])),
                     ("paper (published)", *(fmt(x, ".3e") for x in (paper or [None, None])[:2]))])


def sec_modal(lines, modal):
    """Modal replay table and the reduced vs augmented model comparison."""
    lines += ["## Modal convergence (ours)", ""]
    rep = as_dict(modal.get("replay"))
    if not rep and not as_dict(modal.get("augmented")):
        skip_note(lines, "no `modal` block in results.json (e.g. a --quick run)")
        return
    idx = ("J_eta_max", "J_dT_rms_kN", "J_dT_max_kN")
    if rep:
        dev = as_dict(modal.get("replay_rel_dev_vs_N8"))
        lines += ["Recorded N = 4 closed-loop damper forces replayed open-loop into models with N modes per rope; "
                  "deviation = largest relative deviation of the three indices from the N = 8 replay.", ""]
        rows = [(k, *(fmt(as_dict(rep[k]).get(i)) for i in idx), pct(dev.get(k), ".2f") if k in dev else "-")
                for k in sorted(rep, key=mode_no)]
        lines += md_table(("model", "J_eta_max [-]", "J_dT_rms [kN]", "J_dT_max [kN]", "rel. dev. vs N8"), rows)
    aug = as_dict(modal.get("augmented"))
    if aug:
        lines += ["### Reduced vs augmented (rope + catenary) reference model"
                  + (f" (augmented N = {aug['N_augmented']})" if "N_augmented" in aug else ""), ""]
        rows = [(lab, *(fmt(as_dict(aug.get(k)).get(i)) for i in idx))
                for k, lab in (("reduced", "reduced"), ("augmented", "augmented"))]
        rows.append(("rel. deviation", *(pct(as_dict(aug.get("rel_dev")).get(i), ".2f") for i in idx)))
        lines += md_table(("model", "J_eta_max [-]", "J_dT_rms [kN]", "J_dT_max [kN]"), rows)
    else:
        lines += ["_No augmented-model comparison in the modal block._", ""]


def sec_dt(lines, dt_check):
    """Relative index change when dt is halved, per strategy."""
    lines += ["## Time-step halving (ours)", ""]
    entries = {k: v for k, v in dt_check.items() if isinstance(v, dict)}
    if not entries:
        skip_note(lines, "no `dt_check` block in results.json (e.g. a --quick run)")
        return
    lines += ["Relative change of the index when dt is halved, nominal case.", ""]
    rows = [(s, pct(as_dict(entries[s]).get("J_eta_max"), ".3f"), pct(as_dict(entries[s]).get("J_dT_rms"), ".3f"),
             fmt(as_dict(entries[s]).get("dt_s"))) for s in strategy_order(entries)]
    lines += md_table(("strategy", "rel. change J_eta_max", "rel. change J_dT_rms", "dt [s]"), rows)


def sec_opd(lines, opd):
    """Optimised passive damping: optimum, cp used, the paper's cp and the search size."""
    lines += ["## Optimised passive damping (OPD)", ""]
    if not opd:
        skip_note(lines, "no `opd` block in results.json")
        return
    ev = opd.get("evaluated") or []
    rows = [("cp_opt [N s/m] (ours)", fmt(opd.get("cp_opt"), ".6g")),
            ("J_OPD at cp_opt [-] (ours)", fmt(opd.get("J_opd_opt"))),
            ("cp used in the OPD runs [N s/m] (ours)", fmt(opd.get("cp_used"), ".6g")),
            ("cp of the paper [N s/m] (paper, published)", fmt(opd.get("paper_cp"), ".6g")),
            ("evaluated damping values", str(len(ev)) if isinstance(ev, list) else "n/a")]
    for k, lab in (("J_eta_max_opt", "J_eta_max at cp_opt [-] (ours)"),
                   ("J_dT_rms_kN_opt", "J_dT_rms at cp_opt [kN] (ours)")):
        if k in opd:
            rows.append((lab, fmt(opd[k])))
    lines += md_table(("item", "value"), rows)
    if opd.get("note"):
        lines += [f"Note: {cell(opd['note'])}", ""]


def sec_sensitivity(lines, runs, labels):
    """One-factor-at-a-time sensitivity table (UC and the MRD strategies per case)."""
    lines += ["## One-factor-at-a-time sensitivity (Table 8 analogue, ours)", ""]
    present = [c for c in SENSITIVITY_CASES if any(f"{c}/{s}" in runs for s in STRATEGIES)] + \
        sorted({split_key(k)[0] for k in runs if CASE_RE.match(split_key(k)[0])} - set(SENSITIVITY_CASES))
    if not present:
        skip_note(lines, "no sensitivity runs in results.json (e.g. a --quick run)")
        return
    sens_keys = [k for k in runs if split_key(k)[0] in present]
    mrd = [s for s in strategy_order(split_key(k)[1] for k in sens_keys)
           if s in MRD_STRATEGIES or any(as_dict(runs[k].get("actuator")) for k in sens_keys if split_key(k)[1] == s)]
    headers = ["case", "factor", "J_eta_max UC [-]"]
    for s in mrd:
        headers += [f"Ms {s} [-]", f"J_eta_tilde_rms {s} [-]", f"J_dT_max {s} [kN]"]
    rows, uc_note = [], False
    nominal_uc = as_dict(runs.get("nominal/UC"))
    for c in present:
        f, lvl = case_level(c)
        fac = f"{FACTORS[f][1]} = {lvl:g} {FACTORS[f][2]}" if f in FACTORS else c
        uc = as_dict(runs.get(f"{c}/UC"))
        if uc:
            uc_txt = fmt(uc.get("J_eta_max"))
        elif f == "I" and nominal_uc:
            uc_txt, uc_note = fmt(nominal_uc.get("J_eta_max")) + " (a)", True
        else:
            uc_txt = "not run"
        row = [c, fac, uc_txt]
        for s in mrd:
            r = as_dict(runs.get(f"{c}/{s}"))
            if r:
                row += [fmt(r.get("Ms"), "+.4f"), fmt(r.get("J_eta_tilde_rms")), fmt(r.get("J_dT_max_kN"))]
            else:
                row += ["not run"] * 3
        rows.append(row)
    lines += md_table(headers, rows)
    lines += ["Strategies: " + "; ".join(labels.get(s, s) for s in ["UC"] + mrd) + ".", ""]
    if uc_note:
        lines += ["(a) UC does not depend on the damper current limit: value of the nominal UC run.", ""]


