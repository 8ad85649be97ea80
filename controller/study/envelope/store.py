"""Envelope results on disk: one Parquet file per finished run under `<out>/runs/`, written to a temporary
name and renamed (a kill leaves no half-written point), a manifest that ties the directory to one spec and
configuration, and the consolidated table `<out>/envelope.parquet`. A re-run lists the finished runs and
skips them. Not RT-safe.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from plant_sim.config import ConfigError

MANIFEST = "manifest.json"


class RunStore:
    """Per-run Parquet files of one sweep in `out`. `manifest` (spec digest and configuration hashes) must
    match the one already in `out`: a directory holds one sweep only."""

    def __init__(self, out: str | Path, manifest: dict):
        self.out = Path(out)
        self.runs_dir = self.out / "runs"
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        path = self.out / MANIFEST
        if path.exists():
            old = json.loads(path.read_text())
            if old != manifest:
                diff = sorted(k for k in set(old) | set(manifest) if old.get(k) != manifest.get(k))
                raise ConfigError(f"{self.out}: holds another sweep (differs in {', '.join(diff)}); "
                                  f"choose a new --out or remove it")
        else:
            path.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")

    def done(self) -> set[str]:
        """Ids of the finished runs (their files exist)."""
        return {p.stem for p in self.runs_dir.glob("*.parquet")}

    def write(self, record: dict) -> Path:
        """Store one run's record atomically (temporary file, fsync, rename)."""
        final = self.runs_dir / f"{record['run_id']}.parquet"
        tmp = final.with_suffix(".parquet.tmp")
        pq.write_table(pa.Table.from_pylist([record]), tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, final)
        return final

    def table(self) -> pa.Table:
        """Every finished run, ordered by point index and strategy."""
        files = sorted(self.runs_dir.glob("*.parquet"))
        if not files:
            return pa.table({})
        tables = [pq.read_table(f) for f in files]
        table = pa.concat_tables(tables, promote_options="default")
        return table.sort_by([("index", "ascending"), ("strategy", "ascending")])

    def consolidate(self) -> Path:
        """Write `<out>/envelope.parquet` with every finished run; returns its path."""
        path = self.out / "envelope.parquet"
        pq.write_table(self.table(), path)
        return path
