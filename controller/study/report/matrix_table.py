"""The report.md section of results.json `matrix`: every strategy on every disturbance set, the bound, the
share of time the demand lay outside the attainable set and who was actuator-bound at the worst instant.
Not RT-safe (offline rendering)."""
from __future__ import annotations

from controller.study.report.format import as_dict, cell, fmt, md_table, skip_note

STAGE_SHORT = (("acceleration", "acc"), ("constant", "const"), ("deceleration", "dec"))


def sec_matrix(lines, matrix):
    """Disturbance set x strategy: J_eta_max, Ms, Tv, stage-wise dT, demand outside D, worst instant."""
    lines += ["## Disturbance sets x strategies (ours)", ""]
    if not matrix:
        skip_note(lines, "no `matrix` block in results.json")
        return
    lines += ["Nominal case of every disturbance set (docs/disturbance-model.md). `outside D` = share of the "
              "trip the law's demand lay outside the attainable set (projection active); `bound at t*` = the "
              "demand was outside the attainable set at the run's worst instant t* (the dampers, not the law, "
              "decided J_eta_max there). `bound` rows: `hoistctl bound` (docs/opd-search.md, \"Bound\").", ""]
    rows = []
    for name, m in matrix.items():
        m = as_dict(m)
        for s, c in as_dict(m.get("runs")).items():
            c = as_dict(c)
            w = as_dict(c.get("worst"))
            st = as_dict(c.get("stages"))
            dT = " / ".join(f"{fmt(as_dict(st.get(k)).get('J_dT_max_kN'), '.3g')}" for k, _ in STAGE_SHORT)
            ab = w.get("actuator_bound")
            rows.append((cell(name), cell(s), fmt(c.get("J_eta_max")), fmt(c.get("Ms"), "+.4f"),
                         fmt(c.get("Tv_s"), ".3g"), dT,
                         fmt(c.get("demand_outside_pct"), ".1f") if c.get("demand_outside_pct") is not None else "-",
                         fmt(w.get("t_s"), ".2f"), fmt(w.get("dF_kN"), "+.2f"),
                         "-" if ab is None else ("yes" if ab else "no")))
        b = m.get("bound")
        if isinstance(b, dict):
            rows.append((cell(name), "bound", fmt(b.get("J_eta_max_bound")), fmt(b.get("Ms_bound"), "+.4f"),
                         fmt(b.get("Tv_s_bound"), ".3g"), "-", "-", fmt(b.get("t_worst_bound_s"), ".2f"), "-", "-"))
    lines += md_table(("set", "strategy", "J_eta_max [-]", "Ms [-]", "Tv [s]", "dT max acc/const/dec [kN]",
                       "outside D [%]", "t* [s]", "dF(t*) [kN]", "bound at t*"), rows)
    notes = []
    for name, m in matrix.items():
        sm = as_dict(as_dict(m).get("summary"))
        ties = [" = ".join(g) for g in sm.get("ties") or []]
        ab = sm.get("actuator_bound_at_worst") or []
        notes.append(f"* `{cell(name)}`: best {cell(str(sm.get('best')))}; "
                     + (f"tie (J_eta_max within {fmt(sm.get('tie_tolerance'))}): {cell('; '.join(ties))}; " if ties else "no ties; ")
                     + (f"actuator-bound at their worst instant: {cell(', '.join(ab))}" if ab else "no law actuator-bound at its worst instant"))
    lines += notes + [""]
