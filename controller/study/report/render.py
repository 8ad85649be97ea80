"""`render_report`: read results.json and the recorded series, draw the figure set, assemble report.md
from the sections and remove the figures of an earlier render that this one did not draw.
Not RT-safe (file I/O, offline rendering)."""
from __future__ import annotations

import json
import re
from pathlib import Path

from controller.study.report.matrix_table import sec_matrix
from controller.study.report import figures as fg
from controller.study.report import summary_figures as sf
from controller.study.report import tables as tb
from controller.study.report.format import as_dict, cell, isnum
from controller.study.report.runs import (FACTORS, MRD_STRATEGIES, SCHEMA, SENSITIVITY_CASES, case_level,
                                          split_key, strategy_label, strategy_order)
from controller.study.report.series import has_channels, load_series

ETA_MAX_DEFAULT = 0.1
#: file names this package writes (fig01_profile.png ... fig11_sensitivity_summary.png); stale ones are removed
OWN_FIGURE = re.compile(r"^fig(0[1-9]|1[01])_[A-Za-z0-9_]+\.png$")


def render_report(out_dir: Path) -> list[Path]:
    """Render `out_dir/report.md` and `out_dir/figures/*.png` from `out_dir/results.json` and
    `out_dir/series/*.npz`. Returns the written paths (report.md first, then the figures).
    Raises FileNotFoundError if results.json is missing and ValueError if it is not a JSON object.
    Not RT-safe; no simulation."""
    out_dir = Path(out_dir)
    res_path = out_dir / "results.json"
    if not res_path.is_file():
        raise FileNotFoundError(f"{res_path}: results.json not found (run `hoistctl reproduce` first)")
    doc = json.loads(res_path.read_text())
    if not isinstance(doc, dict):
        raise ValueError(f"{res_path}: expected a JSON object (schema {SCHEMA})")
    runs = {k: v for k, v in as_dict(doc.get("runs")).items() if isinstance(v, dict)}
    meta = as_dict(doc.get("meta"))
    eta_max = float(meta["eta_max"]) if isnum(meta.get("eta_max")) else ETA_MAX_DEFAULT
    fdir = out_dir / "figures"
    fdir.mkdir(parents=True, exist_ok=True)
    notes: list[str] = []

    all_strats = strategy_order(split_key(k)[1] for k in runs)
    labels = {s: strategy_label(s, runs, meta) for s in all_strats}
    nominal = [s for s in all_strats if f"nominal/{s}" in runs]
    nom_series = _nominal_series(out_dir, runs, meta, nominal, labels, notes)
    figures, skipped = _draw_figures(out_dir, fdir, doc, runs, labels, nom_series, eta_max, notes)

    lines: list[str] = []
    tb.sec_header(lines, doc, meta, out_dir)
    tb.sec_calibration(lines, as_dict(doc.get("calibration")))
    tb.sec_nominal(lines, runs, meta, labels, nominal)
    tb.sec_stages(lines, runs, nominal, labels)
    sec_matrix(lines, as_dict(doc.get("matrix")))
    tb.sec_actuator(lines, runs, labels)
    tb.sec_gT(lines, as_dict(doc.get("gT")))
    tb.sec_modal(lines, as_dict(doc.get("modal")))
    tb.sec_dt(lines, as_dict(doc.get("dt_check")))
    tb.sec_opd(lines, as_dict(doc.get("opd")))
    tb.sec_sensitivity(lines, runs, labels)
    lines += _figure_list(figures, skipped)
    if notes:
        lines += ["## Notes", ""] + [f"* {cell(n)}" for n in notes] + [""]
    written = {p.name for _t, p in figures}
    for p in fdir.glob("fig*.png"):  # figures of an earlier render that this one did not draw
        if OWN_FIGURE.match(p.name) and p.name not in written:
            p.unlink()
    report = out_dir / "report.md"
    report.write_text("\n".join(lines).rstrip() + "\n")
    return [report] + [p for _t, p in figures]


def _nominal_series(out_dir: Path, runs: dict, meta: dict, nominal: list, labels: dict, notes: list) -> dict:
    """Series of the nominal runs, and of any nominal series file without a run (its label is added)."""
    nom_series = {}
    for s in strategy_order(list(nominal) + [p.name[len("nominal__"):-4] for p in sorted((out_dir / "series").glob(
            "nominal__*.npz"))]):
        d = load_series(out_dir, f"nominal/{s}", notes)
        if d is not None:
            nom_series[s] = d
            labels.setdefault(s, strategy_label(s, runs, meta))
    return nom_series


def _sensitivity_levels(factor: str, runs: dict) -> list[tuple[str, float]]:
    """(case, level) of one factor: the canonical levels, then any other level present in the runs."""
    levels = []
    for c in SENSITIVITY_CASES:
        ff, lvl = case_level(c)
        if ff == factor:
            levels.append((c, lvl))
    extra = sorted({split_key(k)[0] for k in runs if case_level(split_key(k)[0])[0] == factor}
                   - {c for c, _ in levels})
    return levels + [(c, case_level(c)[1]) for c in extra]


def _draw_figures(out_dir: Path, fdir: Path, doc: dict, runs: dict, labels: dict, nom_series: dict,
                  eta_max: float, notes: list) -> tuple[list[tuple[str, Path]], list[tuple[str, str]]]:
    """Draw every figure that the data allows: returns (title, path) drawn and (title, why) skipped."""
    figures: list[tuple[str, Path]] = []
    skipped: list[tuple[str, str]] = []

    def add(title, result):
        path, why = result
        if path is not None:
            figures.append((title, path))
        else:
            skipped.append((title, why))

    prof_src = next((s for s in ("UC",) + tuple(nom_series) if s in nom_series and has_channels(nom_series[s], "l")),
                    None)
    add("Figure 1: operating profile (rope length, speed, acceleration, stage switches)",
        fg.fig_profile(fdir, nom_series.get(prof_src), f"nominal {prof_src}" if prof_src else "nominal"))
    add("Figure 2: rope tensions T1, T2 per strategy", fg.fig_tensions(fdir, nom_series, labels))
    add("Figure 3: imbalance eta with the +/-0.1 band, safety margin and dTd",
        fg.fig_eta(fdir, nom_series, labels, eta_max))
    mrd_nom = {s: d for s, d in nom_series.items() if s in MRD_STRATEGIES or has_channels(d, "Fd_nom")}
    add("Figure 4: differential-force feasibility (Fd_nom vs Fd_a* in [Dmin, Dmax])",
        fg.fig_feasibility(fdir, mrd_nom, labels))
    add("Figure 5: commanded vs applied currents", fg.fig_pairs(fdir, mrd_nom, labels, "currents"))
    add("Figure 6: target vs realised damper forces", fg.fig_pairs(fdir, mrd_nom, labels, "forces"))

    for f in FACTORS:
        levels = _sensitivity_levels(f, runs)
        series = {}
        for c, _lvl in levels:
            for s in ("UC", "BLF-MRD-FT", "BLF-MRD", "SMC-MRD"):
                d = load_series(out_dir, f"{c}/{s}", notes)
                if d is not None:
                    series[(c, s)] = d
        title = f"Figure 7{f}: sensitivity to {FACTORS[f][0]} ({FACTORS[f][1]}), eta(t) per level"
        if not series:
            skipped.append((title, "no sensitivity series (e.g. a --quick run)"))
            continue
        add(title, fg.fig_sensitivity(fdir, f, levels, series, labels, eta_max, runs, nom_series.get("UC")))

    opd = as_dict(doc.get("opd"))
    add("Figure 8: OPD search J_OPD(cp)", fg.fig_opd(fdir, opd) if opd else (None, "no `opd` block"))
    modal = as_dict(doc.get("modal"))
    add("Figure 9: modal convergence", fg.fig_modal(fdir, modal) if modal else (None, "no `modal` block"))
    add("Figure 10: stage-wise dynamic tension difference per strategy", sf.fig_stage_bars(fdir, runs, labels))
    add("Figure 11: J_eta_max against each sensitivity factor", sf.fig_sensitivity_summary(fdir, runs, labels, eta_max))
    return figures, skipped


def _figure_list(figures: list[tuple[str, Path]], skipped: list[tuple[str, str]]) -> list[str]:
    """The "Figures" section: links, one-line notes for the skipped ones, then every figure inline."""
    lines = ["## Figures", ""]
    if figures:
        lines += [f"* [{cell(t)}](figures/{p.name})" for t, p in figures] + [""]
    else:
        lines += ["_No figure could be drawn._", ""]
    for t, why in skipped:
        lines += [f"* _Skipped: {cell(t)} - {cell(why)}._"]
    if skipped:
        lines += [""]
    for t, p in figures:
        lines += [f"### {cell(t)}", "", f"![{cell(t)}](figures/{p.name})", ""]
    return lines
