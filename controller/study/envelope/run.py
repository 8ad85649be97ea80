"""Running an envelope sweep on Dask distributed: a LocalCluster of single-threaded worker processes on
this machine's loopback by default, or the existing scheduler of `scheduler` ("tcp://HOST:PORT"), which is
how a site with a cluster runs thousands of points. Each run is one task carrying its configurations;
records are written as they arrive, so a killed sweep resumes where it stopped; a task whose worker died
is retried (twice) on another. Not RT-safe.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from contextlib import contextmanager, nullcontext
from dataclasses import asdict

from controller.study.envelope.evaluate import evaluate_run
from controller.study.envelope.points import sweep_runs
from controller.study.envelope.spec import EnvelopeSpec
from controller.study.envelope.store import RunStore

#: one thread per worker process and no BLAS/numba thread pools inside it: the workers are the parallelism
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMBA_NUM_THREADS": "1"}


def spec_digest(spec: EnvelopeSpec) -> str:
    """Digest of what decides a sweep's points (not the spec file's path or comments)."""
    doc = asdict(spec)
    doc.pop("path")
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:16]


@contextmanager
def dask_client(scheduler: str | None, workers: int | None):
    """A Dask client: on `scheduler` when given, else on a LocalCluster of `workers` processes (default:
    the cores) listening on 127.0.0.1 only, with no dashboard. Not RT-safe."""
    from distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler, timeout="30s") as client:
            yield client
        return
    n = workers or os.cpu_count() or 1
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, silence_logs=40, env=WORKER_ENV) as cluster, Client(cluster) as client:
        yield client


def run_envelope(spec: EnvelopeSpec, ctrl_values: dict, plant_values: dict, config_hash: str,
                 plant_config_hash: str, out, *, scheduler: str | None = None, workers: int | None = None,
                 progress=None, limit: int | None = None, client=None) -> dict:
    """Run every unfinished run of `spec` and store it in `out`. `progress(n)` is called with the number
    of runs to do and returns the callable to call once per finished run; `limit` stops after that many new runs (a bounded partial
    sweep: the resume path); `client` runs on an already connected Dask client instead of making one.
    Returns {total, skipped (finished before), ran, errors, wall_s, compute_s (first submission to last result), workers,
    scheduler, feedback}.
    Not RT-safe."""
    from distributed import as_completed

    runs = sweep_runs(spec, config_hash, plant_config_hash)
    store = RunStore(out, {"spec": spec_digest(spec), "config_hash": config_hash,
                           "plant_config_hash": plant_config_hash, "runs": len(runs), "feedback": spec.feedback})
    done = store.done()
    todo = [r for r in runs if r.run_id not in done]
    skipped = len(runs) - len(todo)
    if limit is not None:
        todo = todo[:limit]
    t0 = time.perf_counter()
    errors = 0
    tick = progress(len(todo)) if progress else None
    n_workers, compute_s = 0, 0.0
    if todo:
        with (nullcontext(client) if client is not None else dask_client(scheduler, workers)) as c:
            n_workers = len(c.scheduler_info().get("workers", {}))
            t_submit = time.perf_counter()
            # the configurations travel with each task (a few kB): no scattered data that a restarted
            # worker, or a second sweep on the same client releasing the same content keys, could lose
            futures = [c.submit(evaluate_run, r, spec, ctrl_values, plant_values, key=f"envelope-{r.run_id}",
                                pure=False, retries=2) for r in todo]
            for fut in as_completed(futures):
                record = fut.result()
                store.write(record)
                errors += bool(record["error"])
                fut.release()
                if tick:
                    tick()
            compute_s = time.perf_counter() - t_submit
    return {"total": len(runs), "skipped": skipped, "ran": len(todo), "errors": errors,
            "wall_s": time.perf_counter() - t0, "compute_s": compute_s, "workers": n_workers,
            "scheduler": scheduler or ("client" if client is not None else "local"), "feedback": spec.feedback}
