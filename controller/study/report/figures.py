"""The report figures fig01 ... fig09, one function each. Every drawer returns (path, None) when it drew
the figure or (None, why) with the one-line reason it could not (missing series or channels); the data
shown is exactly what the run recorded (no re-simulation). Not RT-safe (offline rendering)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from controller.study.report.canvas import DPI, band_ylim, color_of, new_figure, save, stage_lines
from controller.study.report.format import as_dict, isnum
from controller.study.report.runs import FACTORS, mode_no, strategy_order
from controller.study.report.series import has_channels, stage_times


def fig_profile(fdir: Path, d, case_label: str):
    """Figure 1: rope length, hoisting speed and acceleration derived from l(t), stage switches."""
    if not has_channels(d, "l"):
        return None, "no nominal series with the rope length l(t)"
    t = np.asarray(d["t"], float)
    l = np.asarray(d["l"], float)
    if t.size < 3:
        return None, "nominal series too short to differentiate l(t)"
    v = -np.gradient(l, t)        # hoisting speed sdot = -dl/dt (l = l0 - s)
    a = np.gradient(v, t)
    ts = stage_times(d)
    fig = new_figure((8, 7))
    axs = fig.subplots(3, 1, sharex=True)
    axs[0].plot(t, l, color="k", lw=1.0, label="l(t)")
    axs[0].set_ylabel("vertical rope length l [m]")
    axs[1].plot(t, v, color="tab:blue", lw=1.0, label="speed = -dl/dt")
    axs[1].set_ylabel("hoisting speed [m/s]")
    axs[2].plot(t, a, color="tab:red", lw=1.0, label="acceleration = -d2l/dt2")
    axs[2].set_ylabel("hoisting acceleration [m/s^2]")
    axs[2].set_xlabel("time t [s]")
    for ax in axs:
        stage_lines(ax, ts, label=True)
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
    return save(fig, fdir / "fig01_profile.png"), None


def fig_tensions(fdir: Path, nom: dict, labels: dict):
    """Figure 2: T1 and T2 of every nominal strategy, one panel each."""
    strats = [s for s in nom if has_channels(nom[s], "T1", "T2")]
    if not strats:
        return None, "no nominal series with T1, T2"
    fig = new_figure((8, 2.3 * len(strats) + 0.8))
    axs = np.atleast_1d(fig.subplots(len(strats), 1, sharex=True, squeeze=False)[:, 0])
    for ax, s in zip(axs, strats):
        d = nom[s]
        ax.plot(d["t"], d["T1"] / 1e3, lw=0.9, label="T1 (rope 1)")
        ax.plot(d["t"], d["T2"] / 1e3, lw=0.9, label="T2 (rope 2)")
        stage_lines(ax, stage_times(d))
        ax.set_ylabel("tension [kN]")
        ax.set_title(labels[s], fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axs[-1].set_xlabel("time t [s]")
    fig.suptitle("Rope tensions, nominal case (dotted: stage switches)", fontsize=11)
    return save(fig, fdir / "fig02_tensions.png"), None


def fig_eta(fdir: Path, nom: dict, labels: dict, eta_max: float):
    """Figure 3: eta with the safety band, the margin eta_max - |eta| and dTd, nominal case."""
    strats = [s for s in nom if has_channels(nom[s], "eta")]
    if not strats:
        return None, "no nominal series with eta"
    fig = new_figure((9, 9))
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True)
    for i, s in enumerate(strats):
        d = nom[s]
        c = color_of(s, i)
        ax1.plot(d["t"], d["eta"], lw=0.9, color=c, label=labels[s])
        ax2.plot(d["t"], eta_max - np.abs(d["eta"]), lw=0.9, color=c, label=labels[s])
        if has_channels(d, "dTd"):
            ax3.plot(d["t"], d["dTd"] / 1e3, lw=0.9, color=c, label=labels[s])
    ts = stage_times(nom[strats[0]])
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
    stage_lines(ax1, ts, label=True)
    for ax in (ax2, ax3):
        stage_lines(ax, ts)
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


def fig_feasibility(fdir: Path, nom: dict, labels: dict):
    """Figure 4: Fd_nom and the projected Fd_a* against the attainable band [Dmin, Dmax]."""
    strats = [s for s in nom if has_channels(nom[s], "Fd_nom", "Fd_a", "Dmin", "Dmax")]
    if not strats:
        return None, "no nominal MRD series with Fd_nom, Fd_a, Dmin, Dmax"
    fig = new_figure((9, 2.8 * len(strats) + 0.9))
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
        stage_lines(ax, stage_times(d))
        title = labels[s]
        lim, clipped = band_ylim(lo, hi, (fa,), fn)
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
    return save(fig, fdir / "fig04_force_feasibility.png"), None


def fig_pairs(fdir: Path, nom: dict, labels: dict, kind: str):
    """Figure 5 (`kind` 'currents') or 6 ('forces'): commanded/target vs applied/realised, per damper."""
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
    strats = [s for s in nom if has_channels(nom[s], *need)]
    if not strats:
        return None, f"no nominal MRD series with {', '.join(need)}"
    fig = new_figure((11, 2.6 * len(strats) + 0.9))
    axs = fig.subplots(len(strats), 2, sharex=True, squeeze=False)
    for r, s in enumerate(strats):
        d = nom[s]
        for i in range(2):
            ax = axs[r, i]
            ax.plot(d["t"], np.asarray(d[target[i]], float) / scale, lw=0.9, ls="--", color="tab:blue",
                    label=tl.format(i=i + 1))
            ax.plot(d["t"], np.asarray(d[real[i]], float) / scale, lw=0.8, color="tab:red",
                    label=rl.format(i=i + 1))
            stage_lines(ax, stage_times(d))
            ax.set_title(f"{labels[s]} - damper {i + 1}", fontsize=9)
            ax.set_ylabel(ylab)
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=7)
    for i in range(2):
        axs[-1, i].set_xlabel("time t [s]")
    fig.suptitle(sup, fontsize=10)
    return save(fig, fdir / name), None


def fig_sensitivity(fdir: Path, factor: str, levels: list, series: dict, labels: dict, eta_max: float,
                     runs: dict, nominal_uc):
    """eta(t) per strategy (rows) at the three levels (lines) of one factor."""
    desc, sym, unit = FACTORS[factor]
    strats = strategy_order(s for (_c, s) in series)
    strats = [s for s in strats if s not in ("OPD",)]
    if factor == "I" and nominal_uc is not None and "UC" not in strats:
        strats = ["UC"] + strats
    if not strats:
        return None, f"no sensitivity series for factor {factor}"
    fig = new_figure((9, 2.6 * len(strats) + 0.9))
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
            if not has_channels(d, "eta"):
                continue
            je = as_dict(runs.get(f"{case}/{s}")).get("J_eta_max")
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
    return save(fig, fdir / f"fig07_sensitivity_{factor}.png"), None


def fig_opd(fdir: Path, opd: dict):
    """Figure 8: J_OPD(cp) of the passive-damping search and its component indices."""
    ev = opd.get("evaluated")
    try:
        ev = np.asarray(ev, float)
    except (TypeError, ValueError):
        ev = np.zeros((0, 4))
    if ev.ndim != 2 or ev.shape[0] == 0 or ev.shape[1] < 2:
        return None, "no evaluated OPD points (the search was not run, e.g. --quick)"
    ev = ev[np.argsort(ev[:, 0])]
    fig = new_figure((8, 6.4))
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
        if isnum(v):
            for ax in (ax1, ax2):
                ax.axvline(float(v) / 1e3, color=c, ls=ls, lw=1.0, label=(f"{lab} = {float(v):g} N s/m"
                                                                        if ax is ax1 else None))
    ax1.legend(loc="best", fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.grid(alpha=0.3)
    ax2.set_xlabel("passive damping coefficient cp [kN s/m]")
    return save(fig, fdir / "fig08_opd.png"), None


def fig_modal(fdir: Path, modal: dict):
    """Figure 9: indices of the open-loop force replay per plant model (modal convergence)."""
    rep = as_dict(modal.get("replay"))
    aug = as_dict(modal.get("augmented"))
    groups = [(f"replay {k}", as_dict(rep[k]), "tab:blue") for k in sorted(rep, key=mode_no)]
    for k, lab in (("reduced", "reduced model"), ("augmented", "augmented model")):
        if as_dict(aug.get(k)):
            groups.append((lab, as_dict(aug[k]), "tab:orange" if k == "augmented" else "tab:cyan"))
    if not groups:
        return None, "no modal replay data"
    idx = (("J_eta_max", "J_eta_max [-]"), ("J_dT_max_kN", "J_dT_max [kN]"), ("J_dT_rms_kN", "J_dT_rms [kN]"))
    fig = new_figure((11, 4.0))
    axs = fig.subplots(1, 3)
    x = np.arange(len(groups))
    for ax, (k, ylab) in zip(axs, idx):
        vals = [float(g[1][k]) if isnum(g[1].get(k)) else np.nan for g in groups]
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


