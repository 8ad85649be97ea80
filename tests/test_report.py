"""controller.study.report: report.md and PNG figures from a synthetic results.json + npz series (no simulation)."""
import json
import re
from pathlib import Path

import numpy as np
import pytest

from controller.study.report import band_ylim, render_report

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
STAGES = ("acceleration", "constant", "deceleration")


def _run(j_eta, ms=None, formulation=None, gain_set=None, actuator=None):
    run = {"J_eta_max": j_eta, "Ms": 0.1 - j_eta if ms is None else ms, "Tv_s": max(0.0, 10 * (j_eta - 0.1)),
           "J_eta_tilde_rms": j_eta / 3, "J_dT_max_kN": 400 * j_eta, "J_dT_rms_kN": 150 * j_eta,
           "stages": {s: {"J_dT_max_kN": 100 * j_eta * (k + 1), "J_dT_rms_kN": 50 * j_eta * (k + 1)}
                      for k, s in enumerate(STAGES)},
           "wall_s": 1.5}
    if formulation is not None:
        run.update(formulation=formulation, gain_set=gain_set, actuator=actuator)
    return run


def _actuator(ms_p=None):
    return {"Rp_pct": 3.2, "Ms_p": ms_p, "I_max_A": [0.8, 0.6], "I_rms_A": [0.2, 0.1], "I_rmse_A": [0.01, 0.02],
            "sat_pct": [0.0, 0.0], "proj_peak_kN": 4.0, "proj_rms_kN": 0.5, "dF_err_peak_kN": 1.2,
            "dF_rmse_kN": 0.2, "Fd_nom_peak_kN": 1.0e4, "barrier_guard_pct": 0.0, "demand_cap_pct": 0.1,
            "empty_set_pct": 0.0, "gT_min": -3.8e-4, "gT_max": -2.4e-5}


def _series(amp: float, mrd: bool, n: int = 120, fd_nom_scale: float = 1.0) -> dict:
    t = np.linspace(0.0, 84.0, n)
    stage = np.where(t < 20, 0, np.where(t < 64, 1, 2)).astype(np.int8)
    l = 900.0 - np.cumsum(np.gradient(t) * np.interp(t, [0, 20, 64, 84], [0, 13, 13, 0]))
    eta = amp * np.sin(t / 5.0)
    T1 = 2e5 * (1 + eta)
    T2 = 2e5 * (1 - eta)
    d = {"t": t, "l": l, "T1": T1, "T2": T2, "eta": eta, "eta_tilde": eta - 0.02, "dTd": 4e5 * eta,
         "xm1": 0 * t, "xm2": 0 * t, "xm1_dot": 0 * t, "xm2_dot": 0 * t, "Fm1": 1e3 + 0 * t, "Fm2": 2e3 + 0 * t,
         "I1": 0.5 + 0 * t, "I2": 0.2 + 0 * t, "y": 0 * t, "stage": stage}
    if mrd:
        d.update(Fd_nom=fd_nom_scale * 5e3 * np.sin(t), Fd_a=2e3 * np.sin(t), e_Fa=0 * t, Dmin=-3e3 + 0 * t,
                 Dmax=3e3 + 0 * t, F1_star=1.1e3 + 0 * t, F2_star=1.9e3 + 0 * t, I1_cmd=0.55 + 0 * t,
                 I2_cmd=0.15 + 0 * t, gT=-1e-4 + 0 * t)
    return d


def _write(out: Path, doc: dict, series: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(doc))
    if series:
        (out / "series").mkdir(exist_ok=True)
    for key, d in series.items():
        np.savez_compressed(out / "series" / (key.replace("/", "__") + ".npz"), **d)


def _links(md: str) -> list[str]:
    return re.findall(r"\]\((figures/[^)]+)\)", md)


def _assert_figures_valid(out: Path, md: str, paths: list[Path]) -> set[str]:
    links = set(_links(md))
    for rel in links:
        p = out / rel
        assert p.is_file(), rel
        assert p.read_bytes()[:8] == PNG_MAGIC, rel
    assert {f"figures/{p.name}" for p in paths[1:]} == links
    return {Path(r).name for r in links}


@pytest.fixture()
def full_dir(tmp_path):
    """Nominal UC / BLF-MRD / BLF-MRD-FT, two sensitivity cases, opd, gT, modal, calibration; no dt_check."""
    runs = {
        "nominal/UC": _run(0.127),
        "nominal/BLF-MRD": _run(0.154, formulation="paper", gain_set="paper", actuator=_actuator(-0.05)),
        "nominal/BLF-MRD-FT": _run(0.09, formulation="feedthrough", gain_set="paper", actuator=_actuator()),
        "e_0.04/UC": _run(0.12),
        "e_0.04/BLF-MRD-FT": _run(0.08, formulation="feedthrough", gain_set="paper", actuator=_actuator()),
        "I_0.6/BLF-MRD-FT": _run(0.095, formulation="feedthrough", gain_set="paper", actuator=_actuator()),
    }
    doc = {
        "schema": "hoist-results/1", "config_hash": "abc123", "runs": runs,
        "gT": {"cases": {"nominal": {"min": -3.8e-4, "max": -2.4e-5, "sign_constant": True}},
               "ours_per_kN_s2": [2.4e-2, 3.8e-1], "paper_per_kN_s2": [6.5e-4, 2.05e-2], "N": 4},
        "modal": {"replay": {f"N{n}": {"J_eta_max": 0.1 + n * 1e-3, "J_dT_rms_kN": 15.0, "J_dT_max_kN": 36.0}
                             for n in (2, 4, 6, 8)},
                  "replay_rel_dev_vs_N8": {"N2": 0.05, "N4": 0.03, "N6": 0.01},
                  "augmented": {"reduced": {"J_eta_max": 0.104, "J_dT_rms_kN": 15.0, "J_dT_max_kN": 36.0},
                                "augmented": {"J_eta_max": 0.105, "J_dT_rms_kN": 15.1, "J_dT_max_kN": 36.5},
                                "rel_dev": {"J_eta_max": 0.01, "J_dT_rms_kN": 0.007, "J_dT_max_kN": 0.014}}},
        "opd": {"cp_opt": 2400.0, "J_opd_opt": 0.9, "cp_used": 2400.0, "paper_cp": 1e4,
                "evaluated": [[0.0, 1.0, 0.127, 16.0], [2400.0, 0.9, 0.12, 15.0], [5000.0, 0.95, 0.125, 15.5]]},
        "calibration": {"objective": "eta", "fitted": {"delta_L": -3.3e-3, "kappa": -0.95},
                        "figures": [{"figure": "J_eta_max", "paper": 0.138, "model": 0.127, "rel_err": -0.08,
                                     "fitted": True},
                                    {"figure": "deceleration.J_dT_max_kN", "paper": 19.51, "model": 43.3,
                                     "rel_err": 1.22, "fitted": False}]},
        "meta": {"wall_s": 123.4, "quick": False, "dt": 2e-4, "N": 4, "command": "hoistctl reproduce",
                 "disturbance": {"delta_L": -3.3e-3, "kappa": -0.95, "A_w": 0.002}},
    }
    series = {"nominal/UC": _series(0.12, False), "nominal/BLF-MRD": _series(0.15, True, fd_nom_scale=2e3),
              "nominal/BLF-MRD-FT": _series(0.09, True), "e_0.04/UC": _series(0.11, False),
              "e_0.04/BLF-MRD-FT": _series(0.08, True), "I_0.6/BLF-MRD-FT": _series(0.095, True)}
    _write(tmp_path, doc, series)
    return tmp_path


def test_a_full_results_file_renders_every_table_and_figure(full_dir):
    paths = render_report(full_dir)
    assert paths[0] == full_dir / "report.md"
    md = paths[0].read_text()
    for header in ("| figure | paper (published) | model (ours) | rel. error | fitted |",
                   "| strategy | formulation | gain set | J_eta_max [-] | Ms [-] | Tv [s] |",
                   "| strategy | stage | J_dT_max [kN] | R_J max | J_dT_rms [kN] | R_J rms |",
                   "| run | Rp [%] | Ms,p [-] | I_max [A] |",
                   "| run | projection peak [kN] |",
                   "| case | gT min [1/(N s^2)] |",
                   "| model | J_eta_max [-] | J_dT_rms [kN] | J_dT_max [kN] | rel. dev. vs N8 |",
                   "| case | factor | J_eta_max UC [-] |",
                   "## Optimised passive damping (OPD)", "## Figures"):
        assert header in md, header
    assert "hoistctl reproduce" in md and "abc123" in md and "`delta_L`" in md
    # provenance: the feedthrough formulation is ours, never the paper's
    assert "BLF-MRD-FT (ours: feedthrough formulation)" in md
    assert "BLF-MRD-FT (paper" not in md
    assert "paper (published)" in md
    # gT converted to 1/(kN s^2)
    assert "-3.8000e-01" in md
    # stage-wise reduction rate of BLF-MRD-FT vs UC: (0.127 - 0.09)/0.127
    assert f"{100 * (0.127 - 0.09) / 0.127:+.1f}%" in md
    # missing optional block -> one-line note
    assert "_Skipped: no `dt_check` block" in md
    # UC does not depend on Imax: nominal UC value, footnoted
    assert "(a) UC does not depend" in md
    names = _assert_figures_valid(full_dir, md, paths)
    assert {"fig01_profile.png", "fig02_tensions.png", "fig03_eta_margin_dTd.png", "fig04_force_feasibility.png",
            "fig05_currents.png", "fig06_forces.png", "fig07_sensitivity_e.png", "fig07_sensitivity_I.png",
            "fig08_opd.png", "fig09_modal.png", "fig10_stage_dT.png", "fig11_sensitivity_summary.png"} <= names
    assert "fig07_sensitivity_m.png" not in names  # no m_* series
    assert "_Skipped: Figure 7m" in md


def test_a_quick_run_replaces_each_missing_block_by_a_one_line_note(tmp_path):
    doc = {"schema": "hoist-results/1", "config_hash": "q1", "runs": {"nominal/UC": _run(0.127)},
           "gT": {}, "modal": {}, "dt_check": {},
           "opd": {"cp_opt": None, "cp_used": 1e4, "paper_cp": 1e4, "evaluated": []},
           "meta": {"quick": True, "command": "hoistctl reproduce --quick", "wall_s": 10.0}}
    _write(tmp_path, doc, {"nominal/UC": _series(0.12, False, n=40)})
    paths = render_report(tmp_path)
    md = paths[0].read_text()
    for note in ("no `calibration` block", "no `gT` block", "no `modal` block", "no `dt_check` block",
                 "no sensitivity runs", "no run carries an `actuator` block", "no `meta.disturbance`"):
        assert f"_Skipped: {note}" in md, note
    names = _assert_figures_valid(tmp_path, md, paths)
    assert names == {"fig01_profile.png", "fig02_tensions.png", "fig03_eta_margin_dTd.png", "fig10_stage_dT.png"}
    assert "_Skipped: Figure 8" in md and "_Skipped: Figure 4" in md and "_Skipped: Figure 11" in md


def test_a_bare_document_without_series_renders_a_report_without_figures(tmp_path):
    _write(tmp_path, {"runs": {}}, {})
    paths = render_report(tmp_path)
    md = paths[0].read_text()
    assert paths == [tmp_path / "report.md"]
    assert "_Skipped: no nominal runs in results.json._" in md
    assert "expected `hoist-results/1`" in md
    assert _links(md) == []


def test_a_new_render_removes_its_stale_figures_and_notes_an_unreadable_series(tmp_path):
    modal = {"replay": {f"N{n}": {"J_eta_max": 0.1, "J_dT_rms_kN": 15.0, "J_dT_max_kN": 36.0} for n in (2, 4)}}
    doc = {"schema": "hoist-results/1", "config_hash": "s1", "modal": modal,
           "runs": {"nominal/UC": _run(0.127), "e_0.04/UC": _run(0.12)}}
    _write(tmp_path, doc, {"nominal/UC": _series(0.12, False, n=30), "e_0.04/UC": _series(0.11, False, n=30)})
    render_report(tmp_path)
    assert (tmp_path / "figures" / "fig09_modal.png").is_file()
    assert (tmp_path / "figures" / "fig07_sensitivity_e.png").is_file()
    (tmp_path / "figures" / "notes.png").write_bytes(PNG_MAGIC)  # not ours: must survive
    del doc["modal"]
    (tmp_path / "results.json").write_text(json.dumps(doc))
    (tmp_path / "series" / "e_0.04__UC.npz").write_bytes(b"not a zip")
    md = render_report(tmp_path)[0].read_text()
    assert not (tmp_path / "figures" / "fig09_modal.png").exists()
    assert not (tmp_path / "figures" / "fig07_sensitivity_e.png").exists()
    assert (tmp_path / "figures" / "notes.png").exists()
    assert "e_0.04__UC.npz unreadable" in md
    assert "_Skipped: no `modal` block" in md
    for rel in _links(md):
        assert (tmp_path / rel).read_bytes()[:8] == PNG_MAGIC


def test_a_missing_results_file_raises_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError, match="results.json"):
        render_report(tmp_path)


def test_the_feasibility_y_range_clips_only_far_excursions():
    lo, hi = np.full(5, -3.0), np.full(5, 3.0)
    (ylo, yhi), clipped = band_ylim(lo, hi, (np.zeros(5),), np.array([0.0, 1e4, 0, 0, 0]))
    assert clipped and ylo < -3.0 and 3.0 < yhi < 10.0
    (ylo, yhi), clipped = band_ylim(lo, hi, (), np.array([0.0, 7.0, 0, 0, 0]))
    assert not clipped and yhi >= 7.0
    assert band_ylim(np.full(3, np.nan), np.full(3, np.inf), (), None) == (None, False)


def test_the_stage_bars_take_every_nominal_strategy_with_its_own_stage_figures():
    from controller.study.report.summary_figures import stage_table

    runs = {"nominal/BLF-MRD-FT": _run(0.09), "nominal/UC": _run(0.127), "e_0.04/UC": _run(0.12),
            "nominal/SMC-MRD": {"J_eta_max": 0.1, "stages": {"acceleration": {"J_dT_max_kN": float("nan")}}}}
    table = stage_table(runs)
    assert list(table) == ["UC", "BLF-MRD-FT"]          # canonical order; SMC-MRD has no finite stage data
    assert table["UC"]["deceleration"] == {"J_dT_max_kN": 100 * 0.127 * 3, "J_dT_rms_kN": 50 * 0.127 * 3}


def test_the_sensitivity_summary_sorts_each_factor_by_level_and_ignores_other_cases():
    from controller.study.report.summary_figures import sensitivity_table

    runs = {"e_0.06/UC": _run(0.13), "e_0.02/UC": _run(0.11), "e_0.04/BLF-MRD-FT": _run(0.08),
            "I_0.6/BLF-MRD-FT": _run(0.095), "nominal/UC": _run(0.127), "e_0.04/SMC-MRD": {"J_eta_max": None}}
    table = sensitivity_table(runs)
    assert table == {"e": {"UC": [(0.02, 0.11), (0.06, 0.13)], "BLF-MRD-FT": [(0.04, 0.08)]},
                     "I": {"BLF-MRD-FT": [(0.6, 0.095)]}}
