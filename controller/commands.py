"""What every `hoistctl` sub-command module shares: the usage-error exit, the `--config` and
`--disturbance` flags, registering a sub-command that reads the configuration, and loading the
configuration with the flags that override it.

Kept free of heavy imports (and of controller.study / ops / bench / cli) so that the real-time
`controller/service/commands.py` can use it. Not RT-safe (command-line set-up).
"""
from __future__ import annotations

import argparse
import functools
import sys
import tomllib
from pathlib import Path

EXIT_USAGE = 2
#: a run judged FAIL (controller/service/verdict.py): |eta| exceeded safety.eta_max, or a TRIP/FAULT latched
#: that the scenario did not inject (`hoistctl demo`, `soak`, `run --stats-json`)
EXIT_VERDICT = 3
#: the exit statuses every sub-command shares; each description adds its own
HELP_CATALOGUE = Path(__file__).with_name("cli_help.toml")
EXITS = "exit status: 0 done, 2 bad argument or configuration (one line on stderr naming the field)"
#: the exit status of the commands that end with a verdict
EXITS_VERDICT = (f"{EXIT_VERDICT} verdict FAIL: |eta| exceeded safety.eta_max, or a TRIP/FAULT latched that the "
                 f"scenario did not inject")


def fail(msg: str) -> int:
    """Report a bad argument on stderr and return the usage exit status (2). Not RT-safe."""
    print(f"hoistctl: error: {msg}", file=sys.stderr)
    return EXIT_USAGE


def package_version() -> str:
    """The installed package's version, or pyproject.toml's when the tree runs uninstalled. Not RT-safe."""
    from importlib import metadata

    try:
        return metadata.version("hoist-tension-control")
    except metadata.PackageNotFoundError:
        import tomllib
        from pathlib import Path

        pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
        return tomllib.loads(pyproject.read_text())["project"]["version"]


def add_config_arg(sp) -> None:
    """The `--config FILE` flag of the sub-commands that read the product configuration."""
    sp.add_argument("--config", default=None, help="configuration TOML (default: config/hoist.toml)")


def add_disturbance_arg(sp, default: str = "config") -> None:
    """The `--disturbance NAME` flag of the sub-commands that simulate the plant (docs/disturbance-model.md)."""
    from plant_sim.sim.disturbance_sets import DISTURBANCE_SETS

    sp.add_argument("--disturbance", default=default, choices=list(DISTURBANCE_SETS),
                    help=f"disturbance set of the simulated plant (default {default}: "
                         f"{'the configuration' if default == 'config' else 'calibrated to the paper'}; "
                         f"docs/disturbance-model.md)")


def add_direction_arg(sp) -> None:
    """The `--direction up|down` flag of the sub-commands that run a trip (overrides profile.direction;
    docs/method.md §3 sign convention)."""
    sp.add_argument("--direction", default=None, choices=["up", "down"],
                    help="trip direction: up hoists (the vertical rope shortens from rope.l0), down lowers "
                         "(it lengthens to rope.l0) (default from config: profile.direction)")


def described(description: str, *examples: str) -> dict:
    """The `add_parser` keywords of a sub-command's `--help`: the description (what it does, what it prints
    or writes, its exit statuses) and an "examples:" epilog, both kept as written. Not RT-safe."""
    epilog = "examples:\n" + "\n".join(f"  {e}" for e in examples) if examples else None
    return {"description": description, "epilog": epilog, "formatter_class": argparse.RawDescriptionHelpFormatter}


@functools.lru_cache(maxsize=1)
def _catalogue() -> dict:
    with HELP_CATALOGUE.open("rb") as fh:
        return tomllib.load(fh)


def help_for(name: str) -> dict:
    """The `add_parser` keywords of sub-command `name`'s `--help`, from controller/cli_help.toml (one
    place that holds every sub-command's description, exit statuses and examples). Not RT-safe."""
    entry = _catalogue()[name]
    return described(entry["description"], *entry["examples"])


def describe(sp, name: str) -> None:
    """Give an already registered parser `sp` the `--help` of sub-command `name`. Not RT-safe."""
    for key, value in help_for(name).items():
        setattr(sp, key, value)


def add_plant_config_arg(sp) -> None:
    """The `--plant-config FILE` flag of the sub-commands that simulate the plant (docs/plant-config.md)."""
    sp.add_argument("--plant-config", default=None, metavar="FILE",
                    help="the simulated plant's configuration: plant sections laid over --config for the plant "
                         "only (model mismatch; docs/plant-config.md); default: the plant is --config")


def add_command(sub, name: str, func, help: str, *, disturbance: str | None = None, plant_config: bool = False,
                **parser_kw):
    """Register the sub-command `name` that reads the product configuration: its parser with `--config`
    (and `--disturbance` with this default when it simulates the plant, `--plant-config` when
    `plant_config`), dispatching to `func`; `parser_kw` goes to `add_parser` (e.g. the keywords of
    `described`). Returns the parser for the sub-command's own flags. Not RT-safe."""
    sp = sub.add_parser(name, help=help, **parser_kw)
    add_config_arg(sp)
    if plant_config:
        add_plant_config_arg(sp)
    if disturbance is not None:
        add_disturbance_arg(sp, disturbance)
    sp.set_defaults(func=func)
    return sp


def load_config_args(args):
    """The configuration of `--config` with the overrides of the flags the sub-command has:
    `--dt` (model.dt), `--modes` (model.N), `--direction` (profile.direction), `--disturbance` (a named set),
    `--case` (an operating case).
    Raises ConfigError naming the field and its allowed range. Not RT-safe."""
    from controller.config import load_config

    return _with_flags(load_config(args.config), args)


def load_configs_args(args):
    """(controller configuration, plant configuration) of `--config` and `--plant-config`, each with the
    overrides of the sub-command's flags (`--dt`, `--modes`, `--direction`, `--disturbance`, `--case` act on
    both). Without `--plant-config` the plant's is the controller's, the same object. Raises ConfigError.
    Not RT-safe."""
    from controller.config import load_config, load_plant_config

    base = load_config(args.config)
    cfg = _with_flags(base, args)
    path = getattr(args, "plant_config", None)
    if path is None:
        return cfg, cfg
    return cfg, _with_flags(load_plant_config(path, base), args)


def config_ids(cfg, plant_cfg, args) -> dict:
    """The JSON keys naming both configurations: `config_hash` (the controller's), `plant_config` (the
    `--plant-config` path, or None) and `plant_config_hash` (the plant's; equal to `config_hash` without
    a plant configuration). Not RT-safe."""
    return {"config_hash": cfg.hash, "plant_config": getattr(args, "plant_config", None),
            "plant_config_hash": plant_cfg.hash}


def _with_flags(cfg, args):
    overrides = {}
    if getattr(args, "dt", None) is not None:
        overrides["model.dt"] = args.dt
    if getattr(args, "modes", None) is not None:
        overrides["model.N"] = args.modes
    if getattr(args, "direction", None) is not None:
        overrides["profile.direction"] = args.direction
    if overrides:
        cfg = cfg.with_overrides(overrides)
    if getattr(args, "disturbance", None) is not None:
        from plant_sim.sim.disturbance_sets import with_disturbance_set

        cfg = with_disturbance_set(cfg, args.disturbance)
    if getattr(args, "case", None) is not None:
        from plant_sim.sim.cases import case_config

        cfg = case_config(cfg, args.case)
    return cfg
