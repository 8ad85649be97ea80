"""`hoistctl` follows command-line conventions: described sub-commands with examples that parse,
--version, a quiet end on a broken pipe, plain progress lines off a terminal and journald priorities."""
import io
import logging
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from controller.cli import EXIT_BROKEN_PIPE, build_parser
from controller.progress import plain_line, progress
from controller.service.journal_log import JournalFormatter, setup_logging, stderr_is_journal

ROOT = Path(__file__).resolve().parent.parent


def _subparsers():
    parser = build_parser()
    return next(a for a in parser._actions if a.dest == "command").choices


def _examples(sp) -> list[str]:
    return [line.strip() for line in (sp.epilog or "").splitlines() if line.strip().startswith("hoistctl ")]


def test_every_subcommand_has_a_description_with_its_exit_statuses_and_at_least_one_example():
    for name, sp in _subparsers().items():
        assert sp.description and len(sp.description) > 60, name
        assert "exit status" in sp.description, name
        assert 1 <= len(_examples(sp)) <= 3, name


def test_every_example_in_the_help_parses_with_the_real_parser():
    parser = build_parser()
    for name, sp in _subparsers().items():
        for example in _examples(sp):
            argv = shlex.split(example)[1:]
            assert argv[0] == name, example
            parser.parse_args(argv)  # argparse exits (SystemExit) on any unknown flag or bad value


def test_the_help_keeps_the_examples_on_their_own_lines(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["reproduce", "--help"])
    out = capsys.readouterr().out
    assert "\nexamples:\n  hoistctl reproduce --quick --out out/quick\n" in out


def test_the_top_level_help_lists_every_subcommand_with_its_one_line_help(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--help"])
    out = " ".join(capsys.readouterr().out.split())  # argparse wraps long help lines
    action = next(a for a in build_parser()._actions if a.dest == "command")
    helps = {c.dest: c.help for c in action._choices_actions}
    assert set(helps) == set(action.choices)
    for name, text in helps.items():
        assert text and f" {name} {' '.join(text.split())}" in out, name


def test_version_prints_the_package_version_and_exits_0(capsys):
    import tomllib

    with pytest.raises(SystemExit) as done:
        build_parser().parse_args(["--version"])
    assert done.value.code == 0
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert capsys.readouterr().out == f"hoistctl {version}\n"


# --- broken pipe ---------------------------------------------------------------------------------------

def _run_with_stdout_closed_early(args: list[str], env=None) -> subprocess.CompletedProcess:
    """Run hoistctl with its stdout on a pipe whose read end is closed before the command writes."""
    r, w = os.pipe()
    os.close(r)  # the reader is gone: the first write that reaches the pipe raises EPIPE
    try:
        proc = subprocess.run([sys.executable, "-m", "controller.cli", *args], stdout=w, stderr=subprocess.PIPE,
                              text=True, cwd=ROOT, timeout=120, env=env)
    finally:
        os.close(w)
    return proc


def test_check_config_into_a_closed_pipe_ends_quietly_with_status_141():
    proc = _run_with_stdout_closed_early(["check-config"])
    assert proc.returncode == EXIT_BROKEN_PIPE == 141
    assert proc.stderr == ""


def test_events_json_into_a_closed_pipe_ends_quietly_with_status_141(tmp_path):
    log = tmp_path / "events.log"
    log.write_text("".join(f'{{"seq": {i}, "t": {1.7e9 + i}, "state": "OK", "reason": "none"}}\n'
                           for i in range(20000)))
    proc = _run_with_stdout_closed_early(["events", "--log", str(log), "--json"])
    assert "Traceback" not in proc.stderr
    assert proc.returncode == 141, proc.stderr


def test_monitor_json_into_a_closed_pipe_ends_quietly_with_status_141_before_its_seconds_run_out():
    pytest.importorskip("zenoh")
    # no service on this endpoint: the monitor still writes its first snapshot at once
    proc = _run_with_stdout_closed_early(["monitor", "--json", "--seconds", "30", "--connect", "tcp/127.0.0.1:17999"])
    assert "Traceback" not in proc.stderr
    assert proc.returncode == 141, proc.stderr


def test_a_reader_taking_one_line_leaves_no_traceback():
    # what `hoistctl check-config | head -1` does: the reader goes away after the first line
    proc = subprocess.Popen([sys.executable, "-m", "controller.cli", "check-config"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, cwd=ROOT)
    first = proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read().decode()
    proc.wait(timeout=120)
    assert first.startswith(b"# ")
    assert "Traceback" not in err and "BrokenPipeError" not in err
    assert proc.returncode in (0, 141)  # 0 when the whole output fitted in the pipe before the reader left


# --- progress off a terminal ---------------------------------------------------------------------------

class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_a_progress_line_shows_done_total_elapsed_and_eta():
    assert plain_line("reproduce", "runs", 12, 40, 45.0) == "reproduce: 12/40 runs, 45 s elapsed, ETA 105 s"
    assert plain_line("opd-search", "simulations", 7, None, 3.2) == "opd-search: 7 simulations, 3 s elapsed"
    assert plain_line("calibrate", "basis simulations", 6, 6, 30.0) == "calibrate: 6/6 basis simulations, 30 s elapsed"


def test_progress_off_a_terminal_prints_at_most_one_line_per_interval_and_the_final_line():
    stream, clock = io.StringIO(), FakeClock()
    with progress("reproduce", stream, min_interval_s=5.0, clock=clock) as board:
        tick = board.add("runs", total=40)
        for _ in range(40):
            clock.t += 1.0  # one run per second: 40 s in all
            tick()
    lines = stream.getvalue().splitlines()
    assert lines[0] == "reproduce: 1/40 runs, 1 s elapsed, ETA 39 s"
    assert lines[1] == "reproduce: 6/40 runs, 6 s elapsed, ETA 34 s"
    assert lines[-1] == "reproduce: 40/40 runs, 40 s elapsed"
    assert len(lines) == 9  # 1, 6, 11, ..., 36 and the final 40


def test_progress_off_a_terminal_times_a_later_phase_from_its_start():
    stream, clock = io.StringIO(), FakeClock()
    with progress("reproduce", stream, min_interval_s=0.0, clock=clock) as board:
        opd = board.add("OPD search simulations")
        clock.t = 100.0
        opd()
        runs = board.add("runs", total=4, start=board.last_tick_t)
        clock.t = 110.0
        runs()
    assert stream.getvalue().splitlines() == ["reproduce: 1 OPD search simulations, 100 s elapsed",
                                              "reproduce: 1/4 runs, 10 s elapsed, ETA 30 s"]


def test_progress_without_any_finished_item_prints_nothing():
    stream = io.StringIO()
    with progress("calibrate", stream, clock=FakeClock()) as board:
        board.add("basis simulations", total=6)
    assert stream.getvalue() == ""


# --- journald priorities -------------------------------------------------------------------------------

def _record(level: int, msg: str = "step %s not applied") -> logging.LogRecord:
    return logging.LogRecord("controller.runtime.rt_setup", level, __file__, 1, msg, ("mlockall",), None)


def test_stderr_is_the_journal_only_when_journal_stream_names_its_device_and_inode(tmp_path):
    with open(tmp_path / "stderr", "w") as f:
        st = os.fstat(f.fileno())
        assert stderr_is_journal(f, {"JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}"})
        assert not stderr_is_journal(f, {"JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino + 1}"})
        assert not stderr_is_journal(f, {"JOURNAL_STREAM": "garbage"})
        assert not stderr_is_journal(f, {})
    assert not stderr_is_journal(io.StringIO(), {"JOURNAL_STREAM": "1:2"})


@pytest.mark.parametrize("level,prefix", [(logging.CRITICAL, "<2>"), (logging.ERROR, "<3>"),
                                          (logging.WARNING, "<4>"), (logging.INFO, "<6>"), (logging.DEBUG, "<7>")])
def test_the_journal_formatter_prefixes_the_syslog_priority_of_each_level(level, prefix):
    line = JournalFormatter("%(message)s").format(_record(level))
    assert line == prefix + "step mlockall not applied"


def test_the_services_own_messages_carry_their_priority_in_the_journal_and_stay_plain_elsewhere(tmp_path):
    from controller.service.journal_log import say

    with open(tmp_path / "stderr", "w+") as f:
        st = os.fstat(f.fileno())
        say(logging.ERROR, "events.log_path = '/x': cannot open the event log", f,
            {"JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}"})
        say(logging.INFO, "stopped (stop_requested)", f, {})
        f.seek(0)
        assert f.read().splitlines() == ["<3>hoistctl run: events.log_path = '/x': cannot open the event log",
                                         "hoistctl run: stopped (stop_requested)"]


def test_the_journal_formatter_prefixes_every_line_of_a_multi_line_record():
    text = JournalFormatter("%(message)s").format(_record(logging.ERROR, "first %s\nsecond"))
    assert text.splitlines() == ["<3>first mlockall", "<3>second"]


def test_setup_logging_under_systemd_writes_prefixed_lines_and_plain_lines_otherwise(tmp_path):
    root = logging.getLogger()
    saved = root.level, list(root.handlers)
    try:
        for journal in (True, False):
            path = tmp_path / f"stderr_{journal}"
            with open(path, "w") as f:
                st = os.fstat(f.fileno())
                env = {"JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}"} if journal else {"JOURNAL_STREAM": "0:0"}
                setup_logging(f, env)
                logging.getLogger("controller.runtime.loop").error("control loop FAULT: %s", "overrun")
                logging.getLogger("controller.runtime.loop").info("not shown below WARNING")
            want = "hoistctl run: ERROR controller.runtime.loop: control loop FAULT: overrun\n"
            assert path.read_text() == ("<3>" + want if journal else want)
        assert sum(h.get_name() == "hoistctl-run" for h in root.handlers) == 1
    finally:
        for h in [h for h in root.handlers if h.get_name() == "hoistctl-run"]:
            root.removeHandler(h)
        root.setLevel(saved[0])


def test_the_progress_and_journal_helpers_stay_off_the_real_time_path():
    probe = ("import sys, json, controller.service.commands, controller.service.journal_log, "
             "controller.runtime, controller.law, controller.safety\n"
             "print(json.dumps(sorted(sys.modules)))")
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "controller.progress" not in r.stdout and '"rich"' not in r.stdout
