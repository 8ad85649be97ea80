"""Rendering of a `hoistctl reproduce` output directory: report.md plus PNG figures. Not RT-safe.

`render_report(out_dir)` reads `out_dir/results.json` (schema hoist-results/1) and the 10 ms time series
`out_dir/series/<case>__<strategy>.npz`, and writes `out_dir/report.md` and `out_dir/figures/*.png`.
It is pure rendering: no simulation, no configuration lookup. Every optional block (calibration, gT,
modal, opd, dt_check, the sensitivity runs, any series file or channel) may be missing or empty (e.g. a
`--quick` run); the section or figure is then replaced by a one-line note.

Provenance rule of the report: every number is produced by this project's implementation ("ours"),
except the values explicitly marked "paper (published)" (the calibration column `paper`, the paper's gT
range and the paper's passive damping cp). BLF-MRD-FT is this project's feedthrough formulation
(docs/control-model.md) and is never labelled as the paper's method.

Figures use matplotlib's object API on the Agg canvas (no pyplot, no global backend switch).
"""
from __future__ import annotations

import json
import math
import re
import zipfile
from pathlib import Path

import numpy as np

SCHEMA = "hoist-results/1"
STRATEGIES = ("UC", "OPD", "SMC-MRD", "BLF-MRD", "BLF-MRD-FT")
MRD_STRATEGIES = ("SMC-MRD", "BLF-MRD", "BLF-MRD-FT")
STAGES = ("acceleration", "constant", "deceleration")
DPI = 120
ETA_MAX_DEFAULT = 0.1

#: default one-line descriptions (used when results.json carries no meta.strategies / formulation)
STRATEGY_DESC = {
    "UC": "uncontrolled (springs only)",
    "OPD": "optimised passive damping",
    "SMC-MRD": "paper formulation, paper gains",
    "BLF-MRD": "paper formulation, paper gains",
    "BLF-MRD-FT": "ours: feedthrough formulation (docs/control-model.md)",
}
COLORS = {"UC": "0.35", "OPD": "tab:orange", "SMC-MRD": "tab:green", "BLF-MRD": "tab:blue",
          "BLF-MRD-FT": "tab:red"}

#: sensitivity factors: prefix -> (description, symbol, unit); canonical levels (spec §9)
FACTORS = {
    "e": ("payload eccentricity", "e", "m"),
    "m": ("payload mass", "ms", "kg"),
    "a": ("hoisting acceleration", "a_h", "m/s^2"),
    "v": ("maximum hoisting speed", "v_max", "m/s"),
    "I": ("maximum damper current", "Imax", "A"),
}
SENSITIVITY_CASES = (
    "e_0.04", "e_0.06", "e_0.08",
    "m_30000", "m_40000", "m_50000",
    "a_0.50", "a_0.65", "a_0.80",
    "v_9", "v_11", "v_13",
    "I_0.6", "I_1.0", "I_1.6",
)
_CASE_RE = re.compile(r"^([emavI])_([0-9]+(?:\.[0-9]+)?)$")
#: file names this module writes (fig01_profile.png ... fig09_modal.png); stale ones are removed
_OWN_FIGURE = re.compile(r"^fig0[1-9]_[A-Za-z0-9_]+\.png$")


# ---------------------------------------------------------------------------------------------- helpers

def _isnum(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


def _fmt(x, spec: str = ".4g") -> str:
    """Number -> text; None / missing / non-numeric -> 'n/a'; NaN/inf shown as such."""
    if isinstance(x, bool):
        return "yes" if x else "no"
    if not _isnum(x):
        return "n/a" if x is None else _cell(str(x))
    x = float(x)
    if not math.isfinite(x):
        return str(x)
    return format(x, spec)


def _pct(x, spec: str = "+.1f") -> str:
    """Fraction -> percent text."""
    if not _isnum(x) or not math.isfinite(float(x)):
        return _fmt(x)
    return format(100.0 * float(x), spec) + "%"


def _pair(v, spec: str = ".3g") -> str:
    """[a, b] -> 'a / b' (per damper)."""
    if isinstance(v, (list, tuple)) and v:
        return " / ".join(_fmt(x, spec) for x in v)
    return _fmt(v, spec)


def _cell(s: str) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def _table(headers, rows) -> list[str]:
    out = ["| " + " | ".join(_cell(h) for h in headers) + " |", "|" + "---|" * len(headers)]
    for r in rows:
        out.append("| " + " | ".join(str(c) for c in r) + " |")
    out.append("")
    return out


def _dict(x) -> dict:
    return x if isinstance(x, dict) else {}


def _skip(lines: list, what: str) -> None:
    lines += [f"_Skipped: {what}._", ""]


def _order(names) -> list[str]:
    names = list(dict.fromkeys(names))
    known = [s for s in STRATEGIES if s in names]
    return known + sorted(n for n in names if n not in STRATEGIES)


def _split_key(key: str) -> tuple[str, str]:
    case, _, strat = str(key).partition("/")
    return case, strat


def _case_level(case: str):
    m = _CASE_RE.match(case)
    return (m.group(1), float(m.group(2))) if m else (None, None)


def _label(strategy: str, runs: dict, meta: dict) -> str:
    """Strategy name with its formulation and gain set; the feedthrough formulation is named as ours."""
    run = _dict(runs.get(f"nominal/{strategy}")) or next(
        (_dict(r) for k, r in runs.items() if _split_key(k)[1] == strategy), {})
    form = run.get("formulation")
    if form == "feedthrough":
        return f"{strategy} (ours: feedthrough formulation)"
    if form == "paper":
        return f"{strategy} (paper formulation)"
    if strategy == "BLF-MRD-FT":
        return f"{strategy} (ours: feedthrough formulation)"
    return strategy


def _color(strategy: str, i: int = 0):
    return COLORS.get(strategy, f"C{(i + 5) % 10}")


def _load_series(out_dir: Path, key: str, notes: list):
    """Series dict of run `key` ('case/strategy') or None (missing or unreadable: a note is recorded)."""
    p = out_dir / "series" / (key.replace("/", "__") + ".npz")
    if not p.is_file():
        return None
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        notes.append(f"series {p.name} unreadable ({type(exc).__name__}); its curves are left out")
        return None
    if "t" not in data:
        notes.append(f"series {p.name} has no time channel 't'; its curves are left out")
        return None
    return data


def _has(d, *keys) -> bool:
    return d is not None and all(k in d and np.size(d[k]) == np.size(d["t"]) for k in keys)


def _stage_times(d) -> list[float]:
    """Times of the stage switches (from the 'stage' channel)."""
    if not _has(d, "stage"):
        return []
    st = np.asarray(d["stage"])
    idx = np.nonzero(np.diff(st) != 0)[0] + 1
    return [float(d["t"][i]) for i in idx]


def _stage_lines(ax, times, label: bool = False) -> None:
    for j, ts in enumerate(times):
        ax.axvline(ts, color="0.55", lw=0.8, ls=":",
                   label=("stage switch" if (label and j == 0) else None))


def _new_figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> Path:
    try:
        fig.tight_layout()
    except Exception:  # noqa: BLE001 - layout is cosmetic; a failed layout must not lose the figure
        pass
    fig.savefig(path, dpi=DPI)
    return path


def _band_ylim(lo_arr, hi_arr, extra=(), nominal=None, reach: float = 1.5):
    """Display y-range of the feasibility plot: returns (ylim, clipped).

    ylim spans the attainable band [Dmin, Dmax] and the attainable command `extra` with a 25 % pad; when
    `nominal` (Fd_nom) stays within `reach` band widths of that band the range is widened to show it
    whole (clipped = False), otherwise Fd_nom is cut at the padded band (clipped = True). ylim is None
    when nothing is finite (matplotlib autoscale)."""
    vals = [np.asarray(lo_arr, float), np.asarray(hi_arr, float)] + [np.asarray(e, float) for e in extra]
    fin = np.concatenate([v[np.isfinite(v)].ravel() for v in vals])
    if fin.size == 0:
        return None, False
    lo, hi = float(fin.min()), float(fin.max())
    span = hi - lo if hi > lo else max(1.0, abs(hi))
    ylo, yhi = lo - 0.25 * span, hi + 0.25 * span
    nf = np.asarray(nominal, float) if nominal is not None else np.array([])
    nf = nf[np.isfinite(nf)]
    if nf.size == 0 or (nf.min() >= ylo and nf.max() <= yhi):
        return (ylo, yhi), False
    if nf.min() >= lo - reach * span and nf.max() <= hi + reach * span:
        pad = 0.05 * (max(hi, nf.max()) - min(lo, nf.min()))
        return (min(ylo, nf.min() - pad), max(yhi, nf.max() + pad)), False
    return (ylo, yhi), True


# ---------------------------------------------------------------------------------------------- figures

def _fig_profile(fdir: Path, d, case_label: str):
    if not _has(d, "l"):
        return None, "no nominal series with the rope length l(t)"
    t = np.asarray(d["t"], float)
    l = np.asarray(d["l"], float)
    if t.size < 3:
        return None, "nominal series too short to differentiate l(t)"
    v = -np.gradient(l, t)        # hoisting speed sdot = -dl/dt (l = l0 - s)
    a = np.gradient(v, t)
    ts = _stage_times(d)
    fig = _new_figure((8, 7))
    axs = fig.subplots(3, 1, sharex=True)
    axs[0].plot(t, l, color="k", lw=1.0, label="l(t)")
    axs[0].set_ylabel("vertical rope length l [m]")
    axs[1].plot(t, v, color="tab:blue", lw=1.0, label="speed = -dl/dt")
    axs[1].set_ylabel("hoisting speed [m/s]")
    axs[2].plot(t, a, color="tab:red", lw=1.0, label="acceleration = -d2l/dt2")
    axs[2].set_ylabel("hoisting acceleration [m/s^2]")
    axs[2].set_xlabel("time t [s]")
    for ax in axs:
        _stage_lines(ax, ts, label=True)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    names = ("acceleration", "constant speed", "deceleration")
    bounds = [float(t[0])] + ts + [float(t[-1])]
    if len(bounds) == 4:
        for k in range(3):
            axs[0].text(0.5 * (bounds[k] + bounds[k + 1]), float(np.nanmax(l)), names[k], ha="center",
                        va="top", fontsize=8, color="0.3")
    axs[0].set_title(f"Operating profile ({case_label}; derived from the recorded rope length; "
                     f"dotted: stage switches)", fontsize=10)
    return _save(fig, fdir / "fig01_profile.png"), None


def _fig_tensions(fdir: Path, nom: dict, labels: dict):
    strats = [s for s in nom if _has(nom[s], "T1", "T2")]
    if not strats:
        return None, "no nominal series with T1, T2"
    fig = _new_figure((8, 2.3 * len(strats) + 0.8))
    axs = np.atleast_1d(fig.subplots(len(strats), 1, sharex=True, squeeze=False)[:, 0])
    for ax, s in zip(axs, strats):
        d = nom[s]
        ax.plot(d["t"], d["T1"] / 1e3, lw=0.9, label="T1 (rope 1)")
        ax.plot(d["t"], d["T2"] / 1e3, lw=0.9, label="T2 (rope 2)")
        _stage_lines(ax, _stage_times(d))
        ax.set_ylabel("tension [kN]")
        ax.set_title(labels[s], fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axs[-1].set_xlabel("time t [s]")
    fig.suptitle("Rope tensions, nominal case (dotted: stage switches)", fontsize=11)
    return _save(fig, fdir / "fig02_tensions.png"), None


def _fig_eta(fdir: Path, nom: dict, labels: dict, eta_max: float):
    strats = [s for s in nom if _has(nom[s], "eta")]
    if not strats:
        return None, "no nominal series with eta"
    fig = _new_figure((9, 9))
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True)
    for i, s in enumerate(strats):
        d = nom[s]
        c = _color(s, i)
        ax1.plot(d["t"], d["eta"], lw=0.9, color=c, label=labels[s])
        ax2.plot(d["t"], eta_max - np.abs(d["eta"]), lw=0.9, color=c, label=labels[s])
        if _has(d, "dTd"):
            ax3.plot(d["t"], d["dTd"] / 1e3, lw=0.9, color=c, label=labels[s])
    ts = _stage_times(nom[strats[0]])
    ax1.axhline(eta_max, color="r", ls="--", lw=0.9, label=f"safety limit +/-{eta_max:g}")
    ax1.axhline(-eta_max, color="r", ls="--", lw=0.9)
    ax1.axhspan(-eta_max, eta_max, color="g", alpha=0.06)
    ax1.set_ylabel("imbalance eta [-]")
    ax1.set_title("Tension imbalance eta = (T1 - T2)/(T1 + T2), nominal case", fontsize=10)
    ax2.axhline(0.0, color="r", lw=0.9, label="margin = 0 (limit reached)")
    ax2.set_ylabel("margin eta_max - |eta| [-]")
    ax2.set_title("Safety margin (negative = violation of the 10 % rule)", fontsize=10)
    ax3.set_ylabel("dTd = T1d - T2d [kN]")
    ax3.set_xlabel("time t [s]")
    ax3.set_title("Dynamic tension difference", fontsize=10)
    _stage_lines(ax1, ts, label=True)
    for ax in (ax2, ax3):
        _stage_lines(ax, ts)
    for ax in (ax1, ax2, ax3):
        ax.grid(alpha=0.3)
    h, lab = ax1.get_legend_handles_labels()
    h2, lab2 = ax2.get_legend_handles_labels()
    h += [x for x, y in zip(h2, lab2) if y.startswith("margin")]
    lab += [y for y in lab2 if y.startswith("margin")]
    fig.legend(h, lab, loc="lower center", ncol=3, fontsize=8)
    try:
        fig.tight_layout(rect=(0, 0.015 + 0.02 * ((len(lab) + 2) // 3), 1, 1))
    except Exception:  # noqa: BLE001 - cosmetic
        pass
    fig.savefig(fdir / "fig03_eta_margin_dTd.png", dpi=DPI)
    return fdir / "fig03_eta_margin_dTd.png", None


def _fig_feasibility(fdir: Path, nom: dict, labels: dict):
    strats = [s for s in nom if _has(nom[s], "Fd_nom", "Fd_a", "Dmin", "Dmax")]
    if not strats:
        return None, "no nominal MRD series with Fd_nom, Fd_a, Dmin, Dmax"
    fig = _new_figure((9, 2.8 * len(strats) + 0.9))
    axs = fig.subplots(len(strats), 1, sharex=True, squeeze=False)[:, 0]
    any_clip = False
    for ax, s in zip(axs, strats):
        d = nom[s]
        t = d["t"]
        lo, hi, fn, fa = (np.asarray(d[k], float) / 1e3 for k in ("Dmin", "Dmax", "Fd_nom", "Fd_a"))
        ax.fill_between(t, np.where(np.isfinite(lo), lo, np.nan), np.where(np.isfinite(hi), hi, np.nan),
                        color="tab:green", alpha=0.2, label="attainable set D = [Dmin, Dmax]")
        ax.plot(t, fn, lw=0.8, color="tab:purple", label="Fd_nom (nominal law output)")
        ax.plot(t, fa, lw=0.9, color="k", ls="--", label="Fd_a* (projected onto D)")
        _stage_lines(ax, _stage_times(d))
        title = labels[s]
        lim, clipped = _band_ylim(lo, hi, (fa,), fn)
        if lim is not None:
            ax.set_ylim(*lim)
        fin = fn[np.isfinite(fn)]
        if clipped:
            any_clip = True
            peak = float(np.max(np.abs(fin)))
            title += f"\ny-range clipped to the band: |Fd_nom| reaches {peak:{'.3e' if peak >= 1e4 else '.3g'}} kN"
        ax.set_title(title, fontsize=9)
        ax.set_ylabel("differential force [kN]")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    axs[-1].set_xlabel("time t [s]")
    fig.suptitle("Differential-force feasibility, nominal case: nominal command Fd_nom vs projected Fd_a* "
                 "inside [Dmin, Dmax]" + ("\n(y-range clipped where Fd_nom leaves the band far)" if any_clip else ""),
                 fontsize=10)
    return _save(fig, fdir / "fig04_force_feasibility.png"), None


def _fig_pairs(fdir: Path, nom: dict, labels: dict, kind: str):
    if kind == "currents":
        need = ("I1_cmd", "I2_cmd", "I1", "I2")
        target, real, scale, unit = ("I1_cmd", "I2_cmd"), ("I1", "I2"), 1.0, "A"
        tl, rl = "commanded current I{i}_cmd", "applied current I{i}"
        ylab, name = "coil current [A]", "fig05_currents.png"
        sup = "Commanded vs applied damper currents, nominal case (current-driver lag and rate limit)"
    else:
        need = ("F1_star", "F2_star", "Fm1", "Fm2")
        target, real, scale, unit = ("F1_star", "F2_star"), ("Fm1", "Fm2"), 1e3, "kN"
        tl, rl = "target force F{i}*", "realised damper force Fm{i}"
        ylab, name = "damper force [kN]", "fig06_forces.png"
        sup = "Allocated target vs realised damper forces, nominal case"
    strats = [s for s in nom if _has(nom[s], *need)]
    if not strats:
        return None, f"no nominal MRD series with {', '.join(need)}"
    fig = _new_figure((11, 2.6 * len(strats) + 0.9))
    axs = fig.subplots(len(strats), 2, sharex=True, squeeze=False)
    for r, s in enumerate(strats):
        d = nom[s]
        for i in range(2):
            ax = axs[r, i]
            ax.plot(d["t"], np.asarray(d[target[i]], float) / scale, lw=0.9, ls="--", color="tab:blue",
                    label=tl.format(i=i + 1))
            ax.plot(d["t"], np.asarray(d[real[i]], float) / scale, lw=0.8, color="tab:red",
                    label=rl.format(i=i + 1))
            _stage_lines(ax, _stage_times(d))
            ax.set_title(f"{labels[s]} - damper {i + 1}", fontsize=9)
            ax.set_ylabel(ylab)
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=7)
    for i in range(2):
        axs[-1, i].set_xlabel("time t [s]")
    fig.suptitle(sup, fontsize=10)
    return _save(fig, fdir / name), None


def _fig_sensitivity(fdir: Path, factor: str, levels: list, series: dict, labels: dict, eta_max: float,
                     runs: dict, nominal_uc):
    """eta(t) per strategy (rows) at the three levels (lines) of one factor."""
    desc, sym, unit = FACTORS[factor]
    strats = _order(s for (_c, s) in series)
    strats = [s for s in strats if s not in ("OPD",)]
    if factor == "I" and nominal_uc is not None and "UC" not in strats:
        strats = ["UC"] + strats
    if not strats:
        return None, f"no sensitivity series for factor {factor}"
    fig = _new_figure((9, 2.6 * len(strats) + 0.9))
    axs = fig.subplots(len(strats), 1, sharex=False, squeeze=False)[:, 0]
    for ax, s in zip(axs, strats):
        drawn = 0
        for j, (case, level) in enumerate(levels):
            d = series.get((case, s))
            note = ""
            if d is None and s == "UC" and factor == "I":
                if j > 0:
                    continue
                d, note = nominal_uc, " (nominal run; UC does not depend on Imax)"
            if not _has(d, "eta"):
                continue
            je = _dict(runs.get(f"{case}/{s}")).get("J_eta_max")
            if je is None:
                je = float(np.max(np.abs(d["eta"])))
            lab = (f"{sym} = {level:g} {unit}, J_eta_max = {je:.4f}" if not note
                   else f"all Imax levels{note}, J_eta_max = {je:.4f}")
            ax.plot(d["t"], d["eta"], lw=0.9, color=f"C{j}", label=lab)
            drawn += 1
        ax.axhline(eta_max, color="r", ls="--", lw=0.9, label=f"limit +/-{eta_max:g}")
        ax.axhline(-eta_max, color="r", ls="--", lw=0.9)
        ax.axhspan(-eta_max, eta_max, color="g", alpha=0.06)
        ax.set_title(labels.get(s, s) + ("" if drawn else " - no series"), fontsize=9)
        ax.set_ylabel("imbalance eta [-]")
        ax.set_xlabel("time t [s]")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    lv = " / ".join(f"{lvl:g}" for _c, lvl in levels)
    fig.suptitle(f"Sensitivity to the {desc} {sym} = {lv} {unit}: tension imbalance eta(t)", fontsize=10)
    return _save(fig, fdir / f"fig07_sensitivity_{factor}.png"), None


def _fig_opd(fdir: Path, opd: dict):
    ev = opd.get("evaluated")
    try:
        ev = np.asarray(ev, float)
    except (TypeError, ValueError):
        ev = np.zeros((0, 4))
    if ev.ndim != 2 or ev.shape[0] == 0 or ev.shape[1] < 2:
        return None, "no evaluated OPD points (the search was not run, e.g. --quick)"
    ev = ev[np.argsort(ev[:, 0])]
    fig = _new_figure((8, 6.4))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(ev[:, 0] / 1e3, ev[:, 1], ".-", lw=0.8, ms=3, color="k", label="J_OPD(cp) (ours)")
    ax1.set_ylabel("J_OPD [-]")
    ax1.set_title("Optimised passive damping search, nominal case: "
                  "J_OPD = 0.5 J_eta_max/J_eta_max,UC + 0.5 J_dT_rms/J_dT_rms,UC", fontsize=9)
    if ev.shape[1] >= 4:
        ax2.plot(ev[:, 0] / 1e3, ev[:, 2], ".-", lw=0.8, ms=3, color="tab:blue", label="J_eta_max (ours)")
        ax2.set_ylabel("J_eta_max [-]", color="tab:blue")
        ax2b = ax2.twinx()
        ax2b.plot(ev[:, 0] / 1e3, ev[:, 3], ".-", lw=0.8, ms=3, color="tab:red", label="J_dT_rms (ours)")
        ax2b.set_ylabel("J_dT_rms [kN]", color="tab:red")
        h1, l1 = ax2.get_legend_handles_labels()
        h2, l2 = ax2b.get_legend_handles_labels()
        ax2.legend(h1 + h2, l1 + l2, loc="best", fontsize=8)
        ax2.set_title("Component indices of the search", fontsize=9)
    else:
        ax2.set_axis_off()
    marks = [("cp_opt", "optimum cp_opt (ours)", "tab:green", "--"),
             ("cp_used", "cp used in the runs (ours)", "tab:purple", ":"),
             ("paper_cp", "cp of the paper (published)", "tab:brown", "-.")]
    for key, lab, c, ls in marks:
        v = opd.get(key)
        if _isnum(v):
            for ax in (ax1, ax2):
                ax.axvline(float(v) / 1e3, color=c, ls=ls, lw=1.0, label=(f"{lab} = {float(v):g} N s/m"
                                                                        if ax is ax1 else None))
    ax1.legend(loc="best", fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.grid(alpha=0.3)
    ax2.set_xlabel("passive damping coefficient cp [kN s/m]")
    return _save(fig, fdir / "fig08_opd.png"), None


def _fig_modal(fdir: Path, modal: dict):
    rep = _dict(modal.get("replay"))
    aug = _dict(modal.get("augmented"))
    groups = [(f"replay {k}", _dict(rep[k]), "tab:blue") for k in sorted(rep, key=_mode_no)]
    for k, lab in (("reduced", "reduced model"), ("augmented", "augmented model")):
        if _dict(aug.get(k)):
            groups.append((lab, _dict(aug[k]), "tab:orange" if k == "augmented" else "tab:cyan"))
    if not groups:
        return None, "no modal replay data"
    idx = (("J_eta_max", "J_eta_max [-]"), ("J_dT_max_kN", "J_dT_max [kN]"), ("J_dT_rms_kN", "J_dT_rms [kN]"))
    fig = _new_figure((11, 4.0))
    axs = fig.subplots(1, 3)
    x = np.arange(len(groups))
    for ax, (k, ylab) in zip(axs, idx):
        vals = [float(g[1][k]) if _isnum(g[1].get(k)) else np.nan for g in groups]
        bars = ax.bar(x, vals, color=[g[2] for g in groups])
        ax.bar_label(bars, fmt="%.4g", fontsize=7)
        ax.margins(y=0.12)
        ax.set_xticks(x)
        ax.set_xticklabels([g[0] for g in groups], rotation=35, ha="right", fontsize=8)
        ax.set_ylabel(ylab)
        ax.set_xlabel("plant model")
        ax.set_title(k, fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    from matplotlib.patches import Patch

    fig.legend(handles=[Patch(color="tab:blue", label="replay into a model with N modes per rope"),
                        Patch(color="tab:cyan", label="reduced model"),
                        Patch(color="tab:orange", label="augmented model (rope + catenary)")], fontsize=8,
               loc="lower center", ncol=3)
    fig.suptitle("Modal convergence: recorded N = 4 closed-loop damper forces replayed open-loop (ours)",
                 fontsize=10)
    try:
        fig.tight_layout(rect=(0, 0.07, 1, 1))
    except Exception:  # noqa: BLE001 - cosmetic
        pass
    fig.savefig(fdir / "fig09_modal.png", dpi=DPI)
    return fdir / "fig09_modal.png", None


def _mode_no(key: str) -> float:
    m = re.search(r"(\d+)", str(key))
    return float(m.group(1)) if m else math.inf


# ---------------------------------------------------------------------------------------------- sections

def _sec_header(lines, doc, meta, out_dir):
    lines += ["# Double-rope mine hoist: tension-balancing study - reproduction report", ""]
    lines += ["**Provenance.** Every number in this report was computed by this project's implementation "
              "(\"ours\"), except the values explicitly marked **paper (published)**: the `paper` column of "
              "the calibration table, the paper's gT range and the paper's passive damping cp. "
              "SMC-MRD and BLF-MRD use the paper's (relative-degree-two) formulation and gains as implemented "
              "here; **BLF-MRD-FT is our feedthrough formulation** (docs/control-model.md), not the paper's "
              "method.", ""]
    rows = [
        ("command", f"`{meta.get('command', 'n/a')}`"),
        ("wall time [s]", _fmt(meta.get("wall_s"), ".1f")),
        ("quick run", _fmt(meta.get("quick")) if "quick" in meta else "n/a"),
        ("configuration hash", f"`{doc.get('config_hash', 'n/a')}`"),
        ("results schema", f"`{doc.get('schema', 'n/a')}`"
         + ("" if doc.get("schema") == SCHEMA else f" (expected `{SCHEMA}`)")),
        ("integration step dt [s]", _fmt(meta.get("dt"))),
        ("modes per rope N", _fmt(meta.get("N"), "g")),
        ("output directory", f"`{out_dir}`"),
    ]
    lines += ["## Run", ""] + _table(("item", "value"), rows)
    dist = _dict(meta.get("disturbance"))
    lines += ["### Disturbance set (docs/disturbance-model.md)", ""]
    if meta.get("disturbance_set"):
        lines += [f"Named set: `{_cell(str(meta['disturbance_set']))}` (`hoistctl reproduce --disturbance`).", ""]
    if dist:
        lines += _table(("parameter", "value (SI)"),
                        [(f"`{k}`", _fmt(v) if _isnum(v) else _cell(json.dumps(v))) for k, v in dist.items()])
    else:
        _skip(lines, "no `meta.disturbance` in results.json")


def _sec_calibration(lines, cal):
    lines += ["## Calibration figures (uncontrolled case)", ""]
    figs = [f for f in (cal.get("figures") or []) if isinstance(f, dict)]
    if not figs:
        _skip(lines, "no `calibration` block in results.json")
        return
    lines += ["Column `paper` = **paper (published)** values (Tables 5, 6, 8); `model` = ours (this run). "
              "Rows marked fitted were used by the disturbance fit; the others are predictions.", ""]
    if cal.get("objective"):
        lines += [f"Objective: `{_cell(cal['objective'])}`.", ""]
    rows = [(_cell(f.get("figure", "?")), _fmt(f.get("paper")), _fmt(f.get("model")), _pct(f.get("rel_err")),
             _fmt(f.get("fitted")) if "fitted" in f else "n/a") for f in figs]
    lines += _table(("figure", "paper (published)", "model (ours)", "rel. error", "fitted"), rows)
    fitted = _dict(cal.get("fitted"))
    if fitted:
        lines += ["Fitted disturbance parameters (ours): "
                  + ", ".join(f"`{k}` = {_fmt(v)}" for k, v in fitted.items()) + ".", ""]


def _sec_nominal(lines, runs, meta, labels, nominal):
    lines += ["## Nominal comparison (ours)", ""]
    if not nominal:
        _skip(lines, "no nominal runs in results.json")
        return
    descs = _dict(meta.get("strategies"))
    rows = []
    for s in nominal:
        r = _dict(runs[f"nominal/{s}"])
        form = r.get("formulation")
        form_txt = {"paper": "paper", "feedthrough": "feedthrough (ours)"}.get(form, _fmt(form) if form else "-")
        rows.append((labels[s], form_txt, _cell(r.get("gain_set", "-")),
                     _fmt(r.get("J_eta_max")), _fmt(r.get("Ms"), "+.4f"), _fmt(r.get("Tv_s"), ".3g"),
                     _fmt(r.get("J_eta_tilde_rms")), _fmt(r.get("J_dT_max_kN")), _fmt(r.get("J_dT_rms_kN")),
                     _fmt(r.get("wall_s"), ".2f")))
    lines += _table(("strategy", "formulation", "gain set", "J_eta_max [-]", "Ms [-]", "Tv [s]",
                     "J_eta_tilde_rms [-]", "J_dT_max [kN]", "J_dT_rms [kN]", "wall [s]"), rows)
    d = [f"* {s}: {_cell(descs.get(s, STRATEGY_DESC.get(s, '')))}" for s in nominal
         if descs.get(s) or STRATEGY_DESC.get(s)]
    if d:
        lines += d + [""]


def _sec_stages(lines, runs, nominal, labels):
    lines += ["## Stage-wise dynamic tension difference (ours)", ""]
    if not nominal:
        _skip(lines, "no nominal runs")
        return
    uc = _dict(runs.get("nominal/UC"))
    if not uc:
        lines += ["_No nominal UC run: reduction rates R_J are not available._", ""]
    else:
        lines += ["R_J = (J_UC - J_C)/J_UC x 100 % against the nominal UC run (positive = reduction).", ""]

    def red(j_c, j_uc):
        if _isnum(j_c) and _isnum(j_uc) and float(j_uc) != 0.0:
            return f"{100.0 * (float(j_uc) - float(j_c)) / float(j_uc):+.1f}%"
        return "n/a"

    rows = []
    for s in nominal:
        r = _dict(runs[f"nominal/{s}"])
        st = _dict(r.get("stages"))
        for stage in STAGES + ("whole cycle",):
            if stage == "whole cycle":
                m, q = r.get("J_dT_max_kN"), r.get("J_dT_rms_kN")
                mu, qu = uc.get("J_dT_max_kN"), uc.get("J_dT_rms_kN")
            else:
                m, q = _dict(st.get(stage)).get("J_dT_max_kN"), _dict(st.get(stage)).get("J_dT_rms_kN")
                us = _dict(_dict(uc.get("stages")).get(stage))
                mu, qu = us.get("J_dT_max_kN"), us.get("J_dT_rms_kN")
            rows.append((labels[s], stage, _fmt(m), red(m, mu) if s != "UC" else "-", _fmt(q),
                         red(q, qu) if s != "UC" else "-"))
    lines += _table(("strategy", "stage", "J_dT_max [kN]", "R_J max", "J_dT_rms [kN]", "R_J rms"), rows)


def _sec_actuator(lines, runs, labels):
    lines += ["## Actuator and feasibility indices of the MRD runs (ours)", ""]
    keys = [k for k in _run_order(runs) if _dict(_dict(runs[k]).get("actuator"))]
    if not keys:
        _skip(lines, "no run carries an `actuator` block")
        return
    lines += ["Per damper values are given as damper 1 / damper 2. Rp: share of time the projection is "
              "active; Ms,p: smallest margin while it is active (n/a = never active).", ""]
    rows1, rows2 = [], []
    for k in keys:
        a = _dict(runs[k]["actuator"])
        case, s = _split_key(k)
        name = f"{case} / {labels.get(s, s)}"
        rows1.append((name, _fmt(a.get("Rp_pct"), ".3g"), _fmt(a.get("Ms_p"), "+.4f"), _pair(a.get("I_max_A")),
                      _pair(a.get("I_rms_A")), _pair(a.get("I_rmse_A")), _pair(a.get("sat_pct"))))
        rows2.append((name, _fmt(a.get("proj_peak_kN"), ".3g"), _fmt(a.get("proj_rms_kN"), ".3g"),
                      _fmt(a.get("dF_err_peak_kN"), ".3g"), _fmt(a.get("dF_rmse_kN"), ".3g"),
                      _fmt(a.get("Fd_nom_peak_kN"), ".3g"), _fmt(a.get("barrier_guard_pct"), ".3g"),
                      _fmt(a.get("demand_cap_pct"), ".3g"), _fmt(a.get("empty_set_pct"), ".3g"),
                      f"{_fmt(a.get('gT_min'), '.3e')} .. {_fmt(a.get('gT_max'), '.3e')}"))
    lines += ["### Projection and currents", ""]
    lines += _table(("run", "Rp [%]", "Ms,p [-]", "I_max [A]", "I_rms [A]", "I_rmse [A]", "saturation [%]"), rows1)
    lines += ["### Forces and guards", ""]
    lines += _table(("run", "projection peak [kN]", "projection RMS [kN]", "dF error peak [kN]",
                     "dF RMSE [kN]", "Fd_nom peak [kN]", "barrier guard [%]", "demand cap [%]",
                     "empty set [%]", "gT range [1/(N s^2)]"), rows2)


def _run_order(runs) -> list[str]:
    cases = list(dict.fromkeys(_split_key(k)[0] for k in runs))
    cases = (["nominal"] if "nominal" in cases else []) + [c for c in SENSITIVITY_CASES if c in cases] + \
        sorted(c for c in cases if c != "nominal" and c not in SENSITIVITY_CASES)
    out = []
    for c in cases:
        strats = _order(_split_key(k)[1] for k in runs if _split_key(k)[0] == c)
        out += [f"{c}/{s}" for s in strats]
    return out


def _sec_gT(lines, gT):
    lines += ["## Control gain gT over the operating envelope (Table 3 analogue)", ""]
    cases = _dict(gT.get("cases"))
    if not cases:
        _skip(lines, "no `gT` block in results.json")
        return
    lines += ["gT recorded along each run of the model used by the controller (ours); "
              "1/(kN s^2) = 1e3 x 1/(N s^2)." + (f" Modes per rope N = {gT['N']}." if "N" in gT else ""), ""]
    order = (["nominal"] if "nominal" in cases else []) + [c for c in SENSITIVITY_CASES if c in cases] + \
        sorted(c for c in cases if c != "nominal" and c not in SENSITIVITY_CASES)
    rows = []
    for c in order:
        e = _dict(cases[c])
        mn, mx = e.get("min"), e.get("max")
        rows.append((c, _fmt(mn, ".4e"), _fmt(mx, ".4e"),
                     _fmt(1e3 * float(mn), ".4e") if _isnum(mn) else "n/a",
                     _fmt(1e3 * float(mx), ".4e") if _isnum(mx) else "n/a", _fmt(e.get("sign_constant"))))
    lines += _table(("case", "gT min [1/(N s^2)]", "gT max [1/(N s^2)]", "gT min [1/(kN s^2)]",
                     "gT max [1/(kN s^2)]", "sign constant"), rows)
    ours, paper = gT.get("ours_per_kN_s2"), gT.get("paper_per_kN_s2")
    lines += _table(("|gT| range [1/(kN s^2)]", "min", "max"),
                    [("ours", *(_fmt(x, ".3e") for x in (ours or [None, None])[:2])),
                     ("paper (published)", *(_fmt(x, ".3e") for x in (paper or [None, None])[:2]))])


def _sec_modal(lines, modal):
    lines += ["## Modal convergence (ours)", ""]
    rep = _dict(modal.get("replay"))
    if not rep and not _dict(modal.get("augmented")):
        _skip(lines, "no `modal` block in results.json (e.g. a --quick run)")
        return
    idx = ("J_eta_max", "J_dT_rms_kN", "J_dT_max_kN")
    if rep:
        dev = _dict(modal.get("replay_rel_dev_vs_N8"))
        lines += ["Recorded N = 4 closed-loop damper forces replayed open-loop into models with N modes per rope; "
                  "deviation = largest relative deviation of the three indices from the N = 8 replay.", ""]
        rows = [(k, *(_fmt(_dict(rep[k]).get(i)) for i in idx), _pct(dev.get(k), ".2f") if k in dev else "-")
                for k in sorted(rep, key=_mode_no)]
        lines += _table(("model", "J_eta_max [-]", "J_dT_rms [kN]", "J_dT_max [kN]", "rel. dev. vs N8"), rows)
    aug = _dict(modal.get("augmented"))
    if aug:
        lines += ["### Reduced vs augmented (rope + catenary) reference model"
                  + (f" (augmented N = {aug['N_augmented']})" if "N_augmented" in aug else ""), ""]
        rows = [(lab, *(_fmt(_dict(aug.get(k)).get(i)) for i in idx))
                for k, lab in (("reduced", "reduced"), ("augmented", "augmented"))]
        rows.append(("rel. deviation", *(_pct(_dict(aug.get("rel_dev")).get(i), ".2f") for i in idx)))
        lines += _table(("model", "J_eta_max [-]", "J_dT_rms [kN]", "J_dT_max [kN]"), rows)
    else:
        lines += ["_No augmented-model comparison in the modal block._", ""]


def _sec_dt(lines, dt_check):
    lines += ["## Time-step halving (ours)", ""]
    entries = {k: v for k, v in dt_check.items() if isinstance(v, dict)}
    if not entries:
        _skip(lines, "no `dt_check` block in results.json (e.g. a --quick run)")
        return
    lines += ["Relative change of the index when dt is halved, nominal case.", ""]
    rows = [(s, _pct(_dict(entries[s]).get("J_eta_max"), ".3f"), _pct(_dict(entries[s]).get("J_dT_rms"), ".3f"),
             _fmt(_dict(entries[s]).get("dt_s"))) for s in _order(entries)]
    lines += _table(("strategy", "rel. change J_eta_max", "rel. change J_dT_rms", "dt [s]"), rows)


def _sec_opd(lines, opd):
    lines += ["## Optimised passive damping (OPD)", ""]
    if not opd:
        _skip(lines, "no `opd` block in results.json")
        return
    ev = opd.get("evaluated") or []
    rows = [("cp_opt [N s/m] (ours)", _fmt(opd.get("cp_opt"), ".6g")),
            ("J_OPD at cp_opt [-] (ours)", _fmt(opd.get("J_opd_opt"))),
            ("cp used in the OPD runs [N s/m] (ours)", _fmt(opd.get("cp_used"), ".6g")),
            ("cp of the paper [N s/m] (paper, published)", _fmt(opd.get("paper_cp"), ".6g")),
            ("evaluated damping values", str(len(ev)) if isinstance(ev, list) else "n/a")]
    for k, lab in (("J_eta_max_opt", "J_eta_max at cp_opt [-] (ours)"),
                   ("J_dT_rms_kN_opt", "J_dT_rms at cp_opt [kN] (ours)")):
        if k in opd:
            rows.append((lab, _fmt(opd[k])))
    lines += _table(("item", "value"), rows)
    if opd.get("note"):
        lines += [f"Note: {_cell(opd['note'])}", ""]


def _sec_sensitivity(lines, runs, labels):
    lines += ["## One-factor-at-a-time sensitivity (Table 8 analogue, ours)", ""]
    present = [c for c in SENSITIVITY_CASES if any(f"{c}/{s}" in runs for s in STRATEGIES)] + \
        sorted({_split_key(k)[0] for k in runs if _CASE_RE.match(_split_key(k)[0])} - set(SENSITIVITY_CASES))
    if not present:
        _skip(lines, "no sensitivity runs in results.json (e.g. a --quick run)")
        return
    sens_keys = [k for k in runs if _split_key(k)[0] in present]
    mrd = [s for s in _order(_split_key(k)[1] for k in sens_keys)
           if s in MRD_STRATEGIES or any(_dict(runs[k].get("actuator")) for k in sens_keys if _split_key(k)[1] == s)]
    headers = ["case", "factor", "J_eta_max UC [-]"]
    for s in mrd:
        headers += [f"Ms {s} [-]", f"J_eta_tilde_rms {s} [-]", f"J_dT_max {s} [kN]"]
    rows, uc_note = [], False
    nominal_uc = _dict(runs.get("nominal/UC"))
    for c in present:
        f, lvl = _case_level(c)
        fac = f"{FACTORS[f][1]} = {lvl:g} {FACTORS[f][2]}" if f in FACTORS else c
        uc = _dict(runs.get(f"{c}/UC"))
        if uc:
            uc_txt = _fmt(uc.get("J_eta_max"))
        elif f == "I" and nominal_uc:
            uc_txt, uc_note = _fmt(nominal_uc.get("J_eta_max")) + " (a)", True
        else:
            uc_txt = "not run"
        row = [c, fac, uc_txt]
        for s in mrd:
            r = _dict(runs.get(f"{c}/{s}"))
            if r:
                row += [_fmt(r.get("Ms"), "+.4f"), _fmt(r.get("J_eta_tilde_rms")), _fmt(r.get("J_dT_max_kN"))]
            else:
                row += ["not run"] * 3
        rows.append(row)
    lines += _table(headers, rows)
    lines += ["Strategies: " + "; ".join(labels.get(s, s) for s in ["UC"] + mrd) + ".", ""]
    if uc_note:
        lines += ["(a) UC does not depend on the damper current limit: value of the nominal UC run.", ""]


# ---------------------------------------------------------------------------------------------- main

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
    runs = {k: v for k, v in _dict(doc.get("runs")).items() if isinstance(v, dict)}
    meta = _dict(doc.get("meta"))
    eta_max = float(meta["eta_max"]) if _isnum(meta.get("eta_max")) else ETA_MAX_DEFAULT
    fdir = out_dir / "figures"
    fdir.mkdir(parents=True, exist_ok=True)
    notes: list[str] = []

    all_strats = _order(_split_key(k)[1] for k in runs)
    labels = {s: _label(s, runs, meta) for s in all_strats}
    nominal = [s for s in all_strats if f"nominal/{s}" in runs]

    # ---- series
    nom_series = {}
    for s in _order(list(nominal) + [p.name[len("nominal__"):-4] for p in sorted((out_dir / "series").glob(
            "nominal__*.npz"))]):
        d = _load_series(out_dir, f"nominal/{s}", notes)
        if d is not None:
            nom_series[s] = d
            labels.setdefault(s, _label(s, runs, meta))

    figures: list[tuple[str, Path]] = []
    skipped: list[tuple[str, str]] = []

    def add(title, result):
        path, why = result
        if path is not None:
            figures.append((title, path))
        else:
            skipped.append((title, why))

    prof_src = next((s for s in ("UC",) + tuple(nom_series) if s in nom_series and _has(nom_series[s], "l")), None)
    add("Figure 1: operating profile (rope length, speed, acceleration, stage switches)",
        _fig_profile(fdir, nom_series.get(prof_src), f"nominal {prof_src}" if prof_src else "nominal"))
    add("Figure 2: rope tensions T1, T2 per strategy", _fig_tensions(fdir, nom_series, labels))
    add("Figure 3: imbalance eta with the +/-0.1 band, safety margin and dTd", _fig_eta(fdir, nom_series, labels,
                                                                                       eta_max))
    mrd_nom = {s: d for s, d in nom_series.items() if s in MRD_STRATEGIES or _has(d, "Fd_nom")}
    add("Figure 4: differential-force feasibility (Fd_nom vs Fd_a* in [Dmin, Dmax])",
        _fig_feasibility(fdir, mrd_nom, labels))
    add("Figure 5: commanded vs applied currents", _fig_pairs(fdir, mrd_nom, labels, "currents"))
    add("Figure 6: target vs realised damper forces", _fig_pairs(fdir, mrd_nom, labels, "forces"))

    for f in FACTORS:
        levels = []
        for c in SENSITIVITY_CASES:
            ff, lvl = _case_level(c)
            if ff == f:
                levels.append((c, lvl))
        extra = sorted({_split_key(k)[0] for k in runs if _case_level(_split_key(k)[0])[0] == f}
                       - {c for c, _ in levels})
        levels += [(c, _case_level(c)[1]) for c in extra]
        series = {}
        for c, _lvl in levels:
            for s in ("UC", "BLF-MRD-FT", "BLF-MRD", "SMC-MRD"):
                d = _load_series(out_dir, f"{c}/{s}", notes)
                if d is not None:
                    series[(c, s)] = d
        title = f"Figure 7{f}: sensitivity to {FACTORS[f][0]} ({FACTORS[f][1]}), eta(t) per level"
        if not series:
            skipped.append((title, "no sensitivity series (e.g. a --quick run)"))
            continue
        add(title, _fig_sensitivity(fdir, f, levels, series, labels, eta_max, runs, nom_series.get("UC")))

    opd = _dict(doc.get("opd"))
    add("Figure 8: OPD search J_OPD(cp)", _fig_opd(fdir, opd) if opd else (None, "no `opd` block"))
    modal = _dict(doc.get("modal"))
    add("Figure 9: modal convergence", _fig_modal(fdir, modal) if modal else (None, "no `modal` block"))

    # ---- report.md
    lines: list[str] = []
    _sec_header(lines, doc, meta, out_dir)
    _sec_calibration(lines, _dict(doc.get("calibration")))
    _sec_nominal(lines, runs, meta, labels, nominal)
    _sec_stages(lines, runs, nominal, labels)
    _sec_actuator(lines, runs, labels)
    _sec_gT(lines, _dict(doc.get("gT")))
    _sec_modal(lines, modal)
    _sec_dt(lines, _dict(doc.get("dt_check")))
    _sec_opd(lines, opd)
    _sec_sensitivity(lines, runs, labels)
    lines += ["## Figures", ""]
    if figures:
        lines += [f"* [{_cell(t)}](figures/{p.name})" for t, p in figures] + [""]
    else:
        lines += ["_No figure could be drawn._", ""]
    for t, why in skipped:
        lines += [f"* _Skipped: {_cell(t)} - {_cell(why)}._"]
    if skipped:
        lines += [""]
    for t, p in figures:
        lines += [f"### {_cell(t)}", "", f"![{_cell(t)}](figures/{p.name})", ""]
    if notes:
        lines += ["## Notes", ""] + [f"* {_cell(n)}" for n in notes] + [""]
    written = {p.name for _t, p in figures}
    for p in fdir.glob("fig*.png"):  # figures of an earlier render that this one did not draw
        if _OWN_FIGURE.match(p.name) and p.name not in written:
            p.unlink()
    report = out_dir / "report.md"
    report.write_text("\n".join(lines).rstrip() + "\n")
    return [report] + [p for _t, p in figures]
