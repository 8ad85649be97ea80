"""Marker ``serial`` for the tests that must not share the machine with other pytest workers: those that
run against the wall clock (loop timing and wake-up latency, real-time sleeps and timers, the service,
plant or demo in real time as processes, anything asserting on overruns or latency in wall time), and
those on a host-wide bus (SocketCAN vcan0: one test's frames would reach another's sockets). They run
serially, after the parallel part (README, "On a fresh machine"; .ci/run): beside other workers they
would measure the machine's load, not the code.

The marker is applied here, by module or by test id, so the test files need no edits. An entry that no
longer names a test function of its module is a collection error (a renamed test must not silently
move into the parallel part).
"""
from __future__ import annotations

import ast
from functools import lru_cache
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent

SERIAL_MODULES = {
    "test_telemetry_service.py",     # demo/run processes in real time; a slow subscriber must not slow the loop
    "test_vcan_socketcan.py",        # vcan0 is one bus for the whole host; natively the cross-process runs are x1
}

# module -> test functions (all parametrisations of each)
SERIAL_TESTS = {
    "test_can_bus.py": [
        "test_a_full_virtual_receiver_queue_fails_the_send_immediately_and_is_counted",   # < 0.1 s wall
    ],
    "test_events.py": [
        "test_hoistctl_ack_reaches_a_running_service_and_is_refused_while_the_cause_persists",   # hoistctl run
    ],
    "test_hil_tools.py": [
        "test_scaled_clock_runs_k_times_slower_than_the_monotonic_clock",          # wall-clock bounds
        "test_hoistctl_plant_applies_a_schedule_and_reports_its_record",            # plant in real time
    ],
    "test_runtime_loop.py": [
        "test_monotonic_clock_sleep_until_returns_at_or_after_the_deadline",      # MonotonicClock, 1 kHz run
        "test_real_signal_during_sleep_runs_its_handler_and_sleep_still_reaches_the_deadline",   # SIGALRM timer
    ],
    "test_service_demo.py": [
        "test_demo_json_has_the_results_schema_keys_and_loop_statistics",          # hoistctl demo, real time
        "test_hoistctl_run_notifies_ready_kicks_the_watchdog_and_stops_cleanly_on_sigterm",   # watchdog pace
        "test_hoistctl_plant_rejects_an_unknown_frame_and_runs_with_injected_faults",         # plant in real time
        "test_a_real_time_demo_hands_the_gil_to_its_loop_within_the_configured_interval_and_restores_it",
    ],
    "test_soak.py": [
        "test_a_short_soak_reports_memory_loop_interlock_and_telemetry_figures",   # real-time soak, overruns
    ],
    "test_telemetry.py": [
        "test_try_put_on_full_slot_drops_without_blocking",                        # wall-time bound
    ],
    "test_netns_cycle.py": [
        "test_every_injected_fault_is_reported_on_the_plc_frame_and_counted_by_the_service_over_udp_multicast",
    ],
}


@lru_cache(maxsize=None)
def _functions(module: str) -> frozenset[str]:
    tree = ast.parse((TESTS / module).read_text(), filename=module)
    return frozenset(n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)))


def _check_lists() -> None:
    for module in sorted(SERIAL_MODULES | set(SERIAL_TESTS)):
        if not (TESTS / module).is_file():
            raise pytest.UsageError(f"tests/conftest.py: serial entry names a missing module tests/{module}")
    for module, names in SERIAL_TESTS.items():
        missing = [n for n in names if n not in _functions(module)]
        if missing:
            raise pytest.UsageError(f"tests/conftest.py: serial entries {missing} are not test functions of "
                                    f"tests/{module}")


def pytest_configure(config):
    _check_lists()


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    wanted = {m: set(names) for m, names in SERIAL_TESTS.items()}
    for item in items:
        module = item.path.name
        name = getattr(item, "originalname", None) or item.name.split("[")[0]
        if module in SERIAL_MODULES or name in wanted.get(module, ()):
            item.add_marker(pytest.mark.serial)
