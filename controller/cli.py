"""hoistctl: command line of the hoist tension-balancing project.

Sub-commands, each defined beside the code it runs:

  simulate        one case with one strategy (controller/study/commands.py)
  opd-search      optimised passive damping search, docs/method.md §7.3 (controller/study/commands.py)
  passive         best passive setting: constant MRD currents minimising J_eta_max (controller/study/passive_command.py)
  calibrate       fit the disturbance model to the paper's uncontrolled figures (controller/study/commands.py)
  bound           the best J_eta_max the two dampers reach on a trip with full knowledge (controller/study/bound_command.py)
  reproduce       the complete numerical study with report and figures (controller/study/commands.py)
  demo            service + simulated plant in one process over an in-process CAN bus (controller/bench/commands.py)
  plant           the CAN-attached simulated plant, with fault injection (controller/bench/plant_command.py)
  replay          a recorded CAN log run back through the control service, offline (controller/bench/replay_command.py)
  run             the control service, systemd ExecStart (controller/service/commands.py)
  monitor         live terminal dashboard over Zenoh telemetry, read-only (controller/ops/commands.py)
  record          record a hoist's telemetry to MCAP (controller/ops/commands.py)
  plot            PNG plots of a `hoistctl record` MCAP file (controller/ops/commands.py)
  foxglove        live Foxglove view: WebSocket server bridging the telemetry (controller/ops/foxglove_command.py)
  opcua           read-only OPC UA server for SCADA, fed by the telemetry (controller/ops/opcua_command.py)
  bus-load        CAN bus-load budget at the configured rate (controller/service/commands.py)
  check-config    validate a configuration file; print it with its hash (controller/service/commands.py)
  study           additional studies: output-feedback (controller/study/commands.py)
  soak            service + CAN plant + telemetry for N minutes (controller/bench/commands.py)
  events          list and filter the interlock event log (controller/ops/commands.py)
  ack             acknowledge a latched TRIP/FAULT of a running service (controller/ops/commands.py)
  validate-model  prove the plant model against independent references (controller/study/commands.py)
  envelope        safe operating envelope swept on Dask distributed (controller/study/envelope/commands.py)

Every error in a configuration file or an argument is reported on stderr with the field and the allowed
range, and the command exits with status 2 before any simulation starts. When stdout is a pipe closed
early (`hoistctl events --json | head -1`) the command ends quietly with status 141 (128 + SIGPIPE, as
a shell reports a process killed by SIGPIPE), so `set -o pipefail` still sees the truncated output.
Building the parser imports no simulator, plotting or telemetry library: each handler imports what it
runs when it is called.
"""
from __future__ import annotations

import argparse
import os
import sys

if sys.argv[1:2] == ["run"]:
    # the control service: SIGUSR1 blocked and the stop signals noted from the first line on, before the
    # imports and the kernel compilation below (controller/service/signals.py)
    from controller.service.signals import hold_at_start
    hold_at_start()

from controller.bench import commands as bench
from controller.bench import replay_command
from controller.bench import plant_command
from controller.commands import fail, package_version
from controller.ops import commands as ops
from controller.ops import foxglove_command, opcua_command
from controller.service import commands as service
from controller.study import bound_command
from controller.study import commands as study
from controller.study import passive_command
from controller.study.envelope import commands as envelope

#: parser registrations in the order `hoistctl --help` lists the sub-commands
_PARSERS = (
    study.add_simulate, study.add_opd_search, passive_command.add_passive, study.add_calibrate, bound_command.add_bound,
    study.add_reproduce,
    bench.add_demo, plant_command.add_plant, replay_command.add_replay, service.add_run,
    ops.add_monitor, ops.add_record, ops.add_plot, foxglove_command.add_parser, opcua_command.add_parser,
    service.add_bus_load, service.add_check_config, study.add_study, bench.add_soak,
    ops.add_events_and_ack, study.add_validate_model, envelope.add_envelope,
)


def build_parser() -> argparse.ArgumentParser:
    """The `hoistctl` parser with every sub-command. Not RT-safe."""
    p = argparse.ArgumentParser(prog="hoistctl", description=__doc__.splitlines()[0],
                                epilog="`hoistctl COMMAND --help` describes a command, its exit statuses and examples.")
    p.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in _PARSERS:
        add(sub)
    return p


#: exit status after stdout's reader went away: 128 + SIGPIPE, what a shell reports for a killed writer
EXIT_BROKEN_PIPE = 141


def main(argv: list[str] | None = None) -> int:
    """Run `hoistctl` (see `_main`); a broken stdout pipe ends it quietly with EXIT_BROKEN_PIPE. Not RT-safe."""
    try:
        status = _main(argv)
        sys.stdout.flush()  # inside the try: the interpreter's own flush at exit would print a traceback
        return status
    except BrokenPipeError:
        # later writes (and the flush at exit) go to /dev/null instead of raising again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE


def _main(argv: list[str] | None = None) -> int:
    """Parse `argv`, check the flags shared by several sub-commands and run the handler; a ConfigError or
    ValueError becomes a one-line message and exit status 2. Not RT-safe."""
    from controller.config import ConfigError

    parser = build_parser()
    args = parser.parse_args(argv)
    for name in ("dt", "csv_period", "control_rate"):
        val = getattr(args, name, None)
        if val is not None and not (val > 0):
            return fail(f"--{name.replace('_', '-')} = {val}: must be > 0")
    # None means "all cores" (reproduce, study); 0 or a negative count is a mistake, not a default
    if getattr(args, "jobs", None) is not None and args.jobs < 1:
        return fail(f"--jobs = {args.jobs}: must be >= 1")
    if getattr(args, "record_every", 1) < 1:
        return fail(f"--record-every = {args.record_every}: must be >= 1")
    try:
        return args.func(args)
    except ConfigError as exc:
        return fail(str(exc))
    except ValueError as exc:
        return fail(str(exc))


if __name__ == "__main__":
    sys.exit(main())
