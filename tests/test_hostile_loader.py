"""Hostile configuration files and start-up settings: the loader never shows a traceback, every refusal names
the file and line or the field, in one bounded line with exit status 2, and `hoistctl check-config` refuses
exactly what `hoistctl run` refuses at start (controller/service/preflight.py `check_start`)."""
from __future__ import annotations

import builtins
import os
import socket
from pathlib import Path

import pytest

from controller.cli import main
from tests.config_copies import with_absolute_table

pytestmark = pytest.mark.hostile

ROOT = Path(__file__).resolve().parent.parent
BASE = (ROOT / "config" / "hoist.toml").read_text()
RATE = 'control_rate_hz    = { value = 500.0, unit = "Hz"'


def _edit(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, f"config/hoist.toml no longer has {old!r}: the test would check another file"
    return text.replace(old, new)


def _local(text: str, tmp_path: Path) -> str:
    """The shipped configuration with the event log in tmp_path (a host-independent start-up)."""
    return with_absolute_table(_edit(text, '"/var/lib/hoistctl/events.jsonl"', f'"{tmp_path / "events.jsonl"}"'))


def _check(argv, capsys) -> tuple[int, str]:
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.err


HOSTILE_FILES = {
    "deeply_nested_array": lambda: _edit(BASE, RATE, 'control_rate_hz    = { value = ' + "[" * 20000 + "]" * 20000
                                         + ', unit = "Hz"'),
    "400_digit_float_field": lambda: _edit(BASE, RATE, 'control_rate_hz    = { value = ' + "9" * 400 + ', unit = "Hz"'),
    "400_digit_integer_field": lambda: _edit(BASE, "rt_priority    = { value = 45,", "rt_priority    = { value = "
                                             + "7" * 400 + ","),
    "200000_entry_array": lambda: _edit(BASE, RATE, 'control_rate_hz    = { value = [' + ",".join(["1"] * 200000)
                                        + '], unit = "Hz"'),
    "5000_digit_integer": lambda: _edit(BASE, RATE, 'control_rate_hz    = { value = ' + "9" * 5000 + ', unit = "Hz"'),
    "syntax_error": lambda: _edit(BASE, RATE, 'control_rate_hz    = { value = 500.0 unit = "Hz"'),
}
WHAT = {"deeply_nested_array": "nested too deeply", "400_digit_float_field": "service.control_rate_hz",
        "400_digit_integer_field": "service.rt_priority", "200000_entry_array": "service.control_rate_hz",
        "5000_digit_integer": "digits",
        "syntax_error": f":{next(i for i, x in enumerate(BASE.splitlines(), 1) if RATE in x)}:38: not valid TOML"}


@pytest.mark.parametrize("case", sorted(HOSTILE_FILES))
def test_a_hostile_file_is_one_bounded_line_naming_the_file_and_what_is_wrong(case, tmp_path, capsys):
    p = tmp_path / f"{case}.toml"
    p.write_text(HOSTILE_FILES[case]())
    rc, err = _check(["check-config", str(p)], capsys)
    assert rc == 2, err
    assert err.count("\n") == 1 and str(p) in err and WHAT[case] in err, err
    assert len(err) <= 700, len(err)   # bounded: a line an operator reads


def test_a_non_utf8_byte_is_reported_with_file_line_and_column(tmp_path, capsys):
    p = tmp_path / "latin1.toml"
    p.write_bytes(BASE.encode().replace(b"demo-site", b"demo-\xe9site"))
    rc, err = _check(["check-config", str(p)], capsys)
    line = next(i for i, x in enumerate(BASE.splitlines(), 1) if "demo-site" in x)
    col = BASE.splitlines()[line - 1].index("demo-site") + 6
    assert rc == 2 and f"{p}:{line}:{col}: not UTF-8 (byte 0xe9)" in err, err


def test_a_directory_a_symlink_loop_and_a_missing_file_are_named_errors(tmp_path, capsys):
    d = tmp_path / "dir.toml"
    d.mkdir()
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    os.symlink(b, a)
    os.symlink(a, b)
    for p, what in ((d, "a directory"), (a, "symbolic links"), (tmp_path / "none.toml", "not found")):
        rc, err = _check(["check-config", str(p)], capsys)
        assert rc == 2 and str(p) in err and what in err and "Traceback" not in err, err


def test_an_unreadable_file_is_a_named_error(tmp_path, capsys, monkeypatch):
    p = tmp_path / "secret.toml"
    p.write_text(BASE)
    real_open = builtins.open

    def denying_open(file, *args, **kw):   # what EACCES looks like even to root (who ignores chmod 000)
        if Path(file) == p:
            raise PermissionError(13, "Permission denied", str(file))
        return real_open(file, *args, **kw)

    monkeypatch.setattr(builtins, "open", denying_open)
    rc, err = _check(["check-config", str(p)], capsys)
    assert rc == 2 and f"{p}: cannot read the configuration file: Permission denied" in err, err


def test_a_file_over_one_mebibyte_is_refused_unread(tmp_path, capsys):
    p = tmp_path / "big.toml"
    p.write_text(BASE + "#" * (1 << 20))
    rc, err = _check(["check-config", str(p)], capsys)
    assert rc == 2 and "bytes, more than the 1048576 allowed" in err, err


START_REFUSALS = {
    "site_wildcard": (('value = "demo-site"', 'value = "**"'), "service.site = '**'"),
    "listen_any_with_loopback_only": (('["tcp/127.0.0.1:7447"]', '["tcp/0.0.0.0:7447"]'),
                                      "telemetry.listen: listen endpoint 'tcp/0.0.0.0:7447'"),
    "rate_not_a_whole_number_of_steps": ((RATE, 'control_rate_hz    = { value = 333.0, unit = "Hz"'),
                                         "service.control_rate_hz = 333 Hz"),
    "missing_tls_ca": (('tls_root_ca     = { value = ""', 'tls_root_ca     = { value = "/nonexistent/ca.pem"'),
                       "/nonexistent/ca.pem"),
}


@pytest.mark.parametrize("case", sorted(START_REFUSALS))
def test_check_config_refuses_what_the_service_refuses_at_start_naming_the_field(case, tmp_path, capsys):
    (old, new), needle = START_REFUSALS[case]
    p = tmp_path / "cfg.toml"
    p.write_text(_local(_edit(BASE, old, new), tmp_path))
    rc, err = _check(["check-config", str(p)], capsys)
    assert rc == 2 and needle in err, err
    # the service refuses it with the same words, before it opens the bus (no "VirtualBus was not properly
    # shut down"), the event log or a Zenoh session
    rc, err = _check(["run", "--config", str(p)], capsys)
    assert rc == 2 and needle in err and "refused" in err, err
    assert "VirtualBus" not in err and not (tmp_path / "events.jsonl").exists(), err


def test_a_taken_telemetry_port_is_refused_by_check_config_and_by_the_service(tmp_path, capsys):
    holder = socket.socket()
    holder.bind(("127.0.0.1", 0))
    holder.listen(1)
    port = holder.getsockname()[1]
    p = tmp_path / "cfg.toml"
    p.write_text(_local(_edit(BASE, '["tcp/127.0.0.1:7447"]', f'["tcp/127.0.0.1:{port}"]'), tmp_path))
    try:
        for argv in (["check-config", str(p)], ["run", "--config", str(p)]):
            rc, err = _check(argv, capsys)
            assert rc == 2 and f"telemetry.listen = 'tcp/127.0.0.1:{port}': port {port} is already in use" in err, err
    finally:
        holder.close()
    rc, err = _check(["check-config", str(p)], capsys)
    assert rc == 0, err


def test_an_event_log_path_that_is_a_directory_is_refused_by_check_config(tmp_path, capsys):
    p = tmp_path / "cfg.toml"
    p.write_text(_edit(BASE, '"/var/lib/hoistctl/events.jsonl"', f'"{tmp_path}"'))
    rc, err = _check(["check-config", str(p)], capsys)
    assert rc == 2 and "events.log_path" in err and "is a directory" in err, err
