"""Summary figures of the study drawn from results.json alone (no series needed): fig10, the stage-wise
dynamic tension difference per strategy as bars, and fig11, J_eta_max against each sensitivity factor's
level per strategy. Every drawer returns (path, None) or (None, why). Not RT-safe (offline rendering)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from plant_sim.model.profile import STAGE_NAMES

from controller.study.report.canvas import color_of, new_figure, save
from controller.study.report.format import as_dict, isnum
from controller.study.report.runs import FACTORS, case_level, split_key, strategy_order

#: (key in a stage entry, panel title) of the two bar panels
STAGE_METRICS = (("J_dT_max_kN", "peak |dT_d| per stage [kN]"), ("J_dT_rms_kN", "RMS dT_d per stage [kN]"))


def _finite(x) -> bool:
    return isnum(x) and bool(np.isfinite(x))


def stage_table(runs: dict, case: str = "nominal") -> dict[str, dict[str, dict[str, float]]]:
    """{strategy: {stage: {metric: value}}} of the runs of `case` that carry finite stage-wise figures,
    strategies in the report's canonical order."""
    table = {}
    for key in strategy_order(split_key(k)[1] for k in runs if split_key(k)[0] == case):
        stages = as_dict(as_dict(runs.get(f"{case}/{key}")).get("stages"))
        rows = {st: {m: float(as_dict(stages.get(st)).get(m)) for m, _ in STAGE_METRICS}
                for st in STAGE_NAMES if all(_finite(as_dict(stages.get(st)).get(m)) for m, _ in STAGE_METRICS)}
        if rows:
            table[key] = rows
    return table


def fig_stage_bars(fdir: Path, runs: dict, labels: dict):
    """Figure 10: stage-wise peak and RMS of the dynamic tension difference, one bar per strategy."""
    table = stage_table(runs)
    if not table:
        return None, "no nominal run with stage-wise dT figures"
    strats = list(table)
    width = 0.8 / len(strats)
    x = np.arange(len(STAGE_NAMES))
    fig = new_figure((8, 6))
    axs = fig.subplots(2, 1, sharex=True)
    for ax, (metric, title) in zip(axs, STAGE_METRICS):
        for i, s in enumerate(strats):
            vals = [table[s].get(st, {}).get(metric, np.nan) for st in STAGE_NAMES]
            bars = ax.bar(x + (i - (len(strats) - 1) / 2) * width, vals, width, color=color_of(s, i),
                          label=labels.get(s, s))
            ax.bar_label(bars, fmt="%.1f", fontsize=7, padding=1)
        ax.set_ylabel(title)
        ax.grid(axis="y", alpha=0.3)
    axs[-1].set_xticks(x, [st.replace("constant", "constant speed") for st in STAGE_NAMES])
    axs[0].legend(loc="upper left", fontsize=8)
    fig.suptitle("Dynamic tension difference per hoisting stage, nominal case", fontsize=11)
    return save(fig, fdir / "fig10_stage_dT.png"), None


def sensitivity_table(runs: dict) -> dict[str, dict[str, list[tuple[float, float]]]]:
    """{factor: {strategy: [(level, J_eta_max), ...] sorted by level}} of the sensitivity runs."""
    table: dict[str, dict[str, list[tuple[float, float]]]] = {}
    for key, run in runs.items():
        case, strategy = split_key(key)
        factor, level = case_level(case)
        j = as_dict(run).get("J_eta_max")
        if factor is None or not _finite(j):
            continue
        table.setdefault(factor, {}).setdefault(strategy, []).append((level, float(j)))
    return {f: {s: sorted(table[f][s]) for s in strategy_order(table[f])} for f in FACTORS if f in table}


def fig_sensitivity_summary(fdir: Path, runs: dict, labels: dict, eta_max: float):
    """Figure 11: J_eta_max against the level of each sensitivity factor, one line per strategy, the
    limit eta_max marked."""
    table = sensitivity_table(runs)
    if not table:
        return None, "no sensitivity runs (e.g. a --quick run)"
    fig = new_figure((4.2 * min(len(table), 3), 3.4 * ((len(table) + 2) // 3)))
    axs = np.atleast_1d(fig.subplots((len(table) + 2) // 3, min(len(table), 3), squeeze=False)).ravel()
    for ax, (factor, per_strategy) in zip(axs, table.items()):
        name, symbol, unit = FACTORS[factor]
        for i, (s, pts) in enumerate(per_strategy.items()):
            lv, j = zip(*pts)
            ax.plot(lv, j, marker="o", lw=1.2, color=color_of(s, i), label=labels.get(s, s))
        ax.axhline(eta_max, color="r", lw=0.9, ls="--", label=f"eta_max = {eta_max:g}")
        ax.set_xlabel(f"{name}, {symbol} [{unit}]")
        ax.set_ylabel("J_eta_max [-]")
        ax.grid(alpha=0.3)
    for ax in axs[len(table):]:
        ax.set_visible(False)
    axs[0].legend(loc="best", fontsize=7)
    fig.suptitle("Sensitivity: worst imbalance per factor level", fontsize=11)
    return save(fig, fdir / "fig11_sensitivity_summary.png"), None
