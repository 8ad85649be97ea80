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

Modules: `render` (render_report: read, draw, assemble, tidy), `tables` (the report.md sections),
`figures` (fig01 ... fig09), `canvas` (the Agg figure surface; matplotlib object API, no pyplot, no global
backend switch), `series` (the npz time series), `runs` (results.json names and run order), `format`
(cell formatting).
"""
from controller.study.report.canvas import band_ylim
from controller.study.report.render import render_report
from controller.study.report.runs import SCHEMA

_band_ylim = band_ylim  # also importable under its private name

__all__ = ["SCHEMA", "band_ylim", "render_report"]
