"""The safe operating envelope: a seeded sweep of operating conditions (grid or Latin hypercube) run on
Dask distributed, one Parquet file per finished point, margin maps and a JSON summary.

Modules: `spec` (the sweep file and its factors), `points` (the points of a spec, each with its seed),
`evaluate` (one point: plant and controller configurations, one closed-loop run, one record), `store`
(per-point Parquet, resume), `run` (the Dask client and the progress), `maps` (margin maps, summary),
`commands` (`hoistctl envelope`). Offline: the real-time path imports none of it. Not RT-safe.
"""
