"""`hoistctl envelope`: the safe operating envelope of a configuration, swept on Dask distributed
(docs/envelope.md). Not RT-safe.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

from controller.commands import add_command, add_plant_config_arg, fail, help_for

SCHEDULER_RE = re.compile(r"^(tcp|tls)://[^\s/:]+:[0-9]{1,5}$")


def cmd_envelope(args) -> int:
    """Run (or resume) the sweep of --spec into --out; write envelope.parquet, the margin maps and
    summary.json; print the summary (JSON with --json)."""
    from controller.config import load_config, load_plant_config
    from controller.progress import progress
    from controller.study.envelope.maps import margin_maps, summary
    from controller.study.envelope.run import run_envelope
    from controller.study.envelope.spec import read_spec
    from controller.study.envelope.store import RunStore  # noqa: F401  (import errors surface before the sweep)

    if args.scheduler is not None and not SCHEDULER_RE.match(args.scheduler):
        return fail(f"--scheduler {args.scheduler!r}: expected tcp://HOST:PORT or tls://HOST:PORT")
    if args.workers is not None and not 1 <= args.workers <= 256:
        return fail(f"--workers {args.workers}: allowed 1..256")
    if args.limit is not None and args.limit < 0:
        return fail(f"--limit {args.limit}: must be >= 0")
    spec = read_spec(args.spec)
    if args.feedback is not None:
        from dataclasses import replace

        spec = replace(spec, feedback=args.feedback)
    cfg = load_config(args.config)
    pcfg = load_plant_config(args.plant_config, cfg) if args.plant_config else cfg
    _check_points(spec, cfg, pcfg)
    out = Path(args.out)
    with progress("envelope") as board:
        info = run_envelope(spec, cfg.as_dict(), pcfg.as_dict(), cfg.hash, pcfg.hash, out,
                            scheduler=args.scheduler, workers=args.workers,
                            progress=lambda n: board.add("runs", n), limit=args.limit)
    from controller.study.envelope.store import RunStore

    store = RunStore(out, json.loads((out / "manifest.json").read_text()))
    table_path = store.consolidate()
    table = store.table()
    eta_max = cfg["safety"]["eta_max"]
    maps = margin_maps(table, spec, eta_max, out)
    doc = summary(table, spec, eta_max, info)
    doc.update(table=str(table_path), maps=[str(p) for p in maps], config_hash=cfg.hash, plant_config_hash=pcfg.hash,
               plant_config=args.plant_config)
    from controller.study.envelope.advisory_export import advisory_table, write_advisory_table

    adv = advisory_table(table, spec, cfg, args.advisory_strategy)
    doc["advisory_table"] = str(write_advisory_table(out / "advisory.json", adv)) if adv else None
    (out / "summary.json").write_text(json.dumps(doc, indent=2) + "\n")
    if args.json:
        print(json.dumps(doc))
        return 0
    print(f"envelope: {info['total']} runs ({info['skipped']} already done, {info['ran']} run, {info['errors']} "
          f"infeasible) on {info['workers'] or '-'} workers in {info['wall_s']:.1f} s, feedback {spec.feedback}")
    for name, s in doc["strategies"].items():
        if "worst_Ms" in s:
            print(f"  {name:11s} worst Ms = {s['worst_Ms']:+.4f} at {s['worst_point']}; safe share "
                  f"{100 * s['safe_share']:.0f} %")
        else:
            print(f"  {name:11s} no finished run")
    print(f"wrote {table_path}, {out / 'summary.json'}, {len(maps)} margin map(s)"
          + (f" and {doc['advisory_table']}" if doc["advisory_table"] else ""))
    return 0


def _check_points(spec, cfg, pcfg) -> None:
    """Every factor and fixed key must name a field of the configuration it sets: checked once, before
    any worker starts (a typo is a usage error, not a column of failed points)."""
    from plant_sim.config import ConfigError

    for f in spec.factors:
        for key in f.keys:
            section, name = key.split(".", 1)
            target = pcfg if f.side == "plant" else cfg
            if section not in target.schema or name not in target.schema[section]:
                raise ConfigError(f"{spec.path}: [factors] {f.name}: sets {key}, which the configuration does "
                                  f"not have")
            if f.mode == "scale" and not isinstance(target[section][name], float):
                raise ConfigError(f"{spec.path}: [factors] {f.name}: scales {key}, which is not a number")
            if f.mode.startswith("add:"):
                bs, bk = f.mode.removeprefix("add:").split(".", 1)
                if bs not in target.schema or bk not in target.schema[bs]:
                    raise ConfigError(f"{spec.path}: [factors] {f.name}: adds to {bs}.{bk}, which the configuration "
                                      f"does not have")
    for key in spec.fixed:
        section, _, name = key.removeprefix("plant.").partition(".")
        if section not in cfg.schema or name not in cfg.schema[section]:
            raise ConfigError(f"{spec.path}: [fixed] {key!r}: not a field of the configuration")


def add_envelope(sub) -> None:
    """Register `hoistctl envelope`."""
    e = add_command(sub, "envelope", cmd_envelope, "safe operating envelope swept on Dask distributed",
                    **help_for("envelope"))
    e.add_argument("--spec", required=True, help="sweep file (TOML: [sweep], [fixed], [factors]; docs/envelope.md)")
    e.add_argument("--out", required=True, help="output directory (runs/, envelope.parquet, margin maps, summary.json)")
    add_plant_config_arg(e)
    e.add_argument("--scheduler", default=None, help="existing Dask scheduler tcp://HOST:PORT (default: a local "
                                                      "cluster on 127.0.0.1)")
    e.add_argument("--workers", type=int, default=None, help="local cluster worker processes (default: the cores)")
    e.add_argument("--limit", type=int, default=None, help="stop after this many new runs (a partial sweep; "
                                                            "a re-run resumes)")
    e.add_argument("--advisory-strategy", default="BLF-MRD-FT",
                   help="strategy whose margins make advisory.json, the service's pre-trip table (grid sweeps "
                        "over a_h; default BLF-MRD-FT)")
    from controller.study.envelope.spec import FEEDBACKS

    e.add_argument("--feedback", choices=FEEDBACKS, default=None,
                   help="what the law sees: the observer's estimate from the noisy sensors, as the service runs it, "
                        "or the plant's full state (default: the spec's [sweep] feedback, itself default observer)")
    e.add_argument("--json", action="store_true", help="print the summary as one JSON object")
