"""Optional real-time set-up of the loop thread; every step is reported, nothing fails the process.

``RealtimeSetup(...).apply()`` returns a list of ``(step, ok, detail)``:

* ``sched_fifo``   -- ``os.sched_setscheduler(0, SCHED_FIFO | SCHED_RESET_ON_FORK, priority)`` for the calling
  thread (a forked child starts SCHED_OTHER; call it
  from the loop thread). Needs CAP_SYS_NICE or an RTPRIO rlimit (systemd: ``LimitRTPRIO=``,
  ``CPUSchedulingPolicy=fifo``).
* ``fair_slice``   -- without SCHED_FIFO (not requested or not permitted): a short time slice under the
  fair scheduler (controller/runtime/fair_slice.py, Linux >= 6.12, unprivileged), so the loop's wake-up
  preempts a busy process instead of waiting for its slice to end. Skipped under SCHED_FIFO.
* ``mlockall``     -- ``mlockall(MCL_CURRENT | MCL_FUTURE)`` via ctypes: no page faults on the loop's
  memory. Needs CAP_IPC_LOCK or a large enough RLIMIT_MEMLOCK (systemd: ``LimitMEMLOCK=infinity``).
* ``cpu_affinity`` -- ``os.sched_setaffinity(0, cpus)`` (pin to an isolated core).
* ``timer_slack``  -- ``prctl(PR_SET_TIMERSLACK, ns)``: the kernel's default 50 us slack on timed
  sleeps of non-RT threads (ignored for SCHED_FIFO threads, which have none).
* ``cpu_dma_latency`` -- write the PM-QoS target (default 0 us) to ``/dev/cpu_dma_latency`` and keep
  the file open (the kernel honours it while it is open): no deep idle states, whose exit latency is
  otherwise added to every wake-up (cyclictest does the same). Needs root.
* ``gc_freeze``    -- ``gc.collect(); gc.freeze(); gc.disable()``: no cyclic-GC pause in the loop. Start-up
  garbage is collected, the survivors moved to the permanent generation, the collector switched off
  (``gc_disable=False``: left on, so a run of hours still collects cyclic garbage, and a collection
  scans only the objects made since the freeze, not the start-up heap of ~140,000 objects).
* ``gil_switch``   -- ``sys.setswitchinterval(s)``: the longest a Python thread keeps the GIL while another
  waits for it. CPython's default 5 ms is 2.5 control periods: a loop thread woken while the telemetry
  publisher or the event-log writer runs Python code waited up to that long for the GIL (the scheduler
  policy does not help -- the GIL is not priority-aware). docs/runtime.md, "GIL switch interval".

A step that is not permitted (or not available) logs a warning and is reported with ``ok=False``; a
step that was not requested is reported ``ok=True, "not requested"``. ``restore()`` undoes what
``apply()`` did (gc re-enabled and unfrozen, memory unlocked, previous scheduler policy and affinity)
and reports the same way; register it as a stop hook of the loop.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import os
import sys
from collections.abc import Iterable

from controller.runtime.fair_slice import fair_slice_ns, set_fair_slice

__all__ = ["RealtimeSetup", "apply_realtime", "format_report", "promote_helper_threads"]

log = logging.getLogger(__name__)

MCL_CURRENT = 1
MCL_FUTURE = 2
PR_SET_TIMERSLACK = 29
PR_GET_TIMERSLACK = 30
#: sched_setscheduler flag (Linux): children of a real-time thread start with the default policy
RESET_ON_FORK = getattr(os, "SCHED_RESET_ON_FORK", 0x40000000)

Report = list[tuple[str, bool, str]]


def _load_libc():
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    except OSError:
        return None


_HINTS = {
    "sched_fifo": "needs CAP_SYS_NICE or RLIMIT_RTPRIO (systemd LimitRTPRIO=/CPUSchedulingPolicy=fifo)",
    "mlockall": "needs CAP_IPC_LOCK or RLIMIT_MEMLOCK (systemd LimitMEMLOCK=infinity)",
    "cpu_affinity": "CPU not in the allowed set (cgroup cpuset?)",
    "timer_slack": "prctl not available",
    "fair_slice": "needs Linux >= 6.12 (EEVDF custom slices) for an effect",
    "cpu_dma_latency": "needs root (write access to /dev/cpu_dma_latency)",
}


class RealtimeSetup:
    """Real-time set-up steps; see the module docstring.

    ``priority`` None skips SCHED_FIFO, ``cpus`` None skips pinning, ``timer_slack_ns`` None skips the
    slack, ``dma_latency_us`` None skips the PM-QoS request. ``libc`` is for tests (an object with ``mlockall``/``munlockall``/``prctl``).
    """

    def __init__(self, *, priority: int | None = 80, lock_memory: bool = True, cpus: Iterable[int] | None = None,
                 timer_slack_ns: int | None = 1, dma_latency_us: int | None = 0, freeze_gc: bool = True,
                 gc_disable: bool = True, gil_switch_s: float | None = None, fair_slice_us: float | None = None,
                 libc=None,
                 dma_latency_path: str = "/dev/cpu_dma_latency") -> None:
        self.priority = priority
        self.lock_memory = lock_memory
        self.cpus = None if cpus is None else sorted(set(int(c) for c in cpus))
        self.timer_slack_ns = timer_slack_ns
        self.freeze_gc = freeze_gc
        self.gc_disable = gc_disable
        self.fair_slice_us = fair_slice_us
        self._prev_slice_ns: int | None = None
        self.gil_switch_s = gil_switch_s
        self._prev_switch: float | None = None
        self.dma_latency_us = dma_latency_us
        self.dma_latency_path = dma_latency_path
        self._dma_fd: int | None = None
        self._libc = libc
        self._prev_sched: tuple[int, int] | None = None
        self._prev_affinity: set[int] | None = None
        self._prev_slack: int | None = None
        self._slack_before: int | None = None
        self._locked = False
        self._gc_frozen = False
        self._gc_was_enabled = True
        self.report: Report = []

    @property
    def libc(self):
        if self._libc is None:
            self._libc = _load_libc()
        return self._libc

    def _fail(self, rep: Report, step: str, exc_or_msg) -> None:
        msg = exc_or_msg if isinstance(exc_or_msg, str) else f"{type(exc_or_msg).__name__}: {exc_or_msg}"
        hint = _HINTS.get(step)
        detail = f"{msg} ({hint})" if hint else msg
        log.warning("real-time set-up step %s not applied: %s; continuing", step, detail)
        rep.append((step, False, detail))

    def _libc_call(self, rep: Report, step: str, name: str, *args, want_zero: bool = True) -> tuple[bool, object]:
        """``(True, libc.<name>(*args))``, or ``(False, None)`` after reporting the step failed: the function
        is not available, it raised, or (``want_zero``) it returned non-zero (errno in the detail)."""
        libc = self.libc
        fn = getattr(libc, name, None) if libc is not None else None
        if fn is None:
            self._fail(rep, step, f"{name} not available")
            return False, None
        try:
            rc = fn(*args)
        except Exception as exc:
            self._fail(rep, step, exc)
            return False, None
        if want_zero and rc != 0:
            err = ctypes.get_errno()
            self._fail(rep, step, f"errno {err} ({os.strerror(err) if err else 'unknown'})")
            return False, None
        return True, rc

    # -- steps: each is called only when requested (see apply) ------------------------------------------
    def _sched_fifo(self, rep: Report, step: str) -> None:
        try:
            lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
            if not lo <= self.priority <= hi:
                self._fail(rep, step, f"priority {self.priority} outside [{lo}, {hi}]")
                return
            prev = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
            # SCHED_RESET_ON_FORK: a child the service forks (a helper tool, a crash handler) starts SCHED_OTHER,
            # never a real-time process nobody configured
            os.sched_setscheduler(0, os.SCHED_FIFO | RESET_ON_FORK, os.sched_param(self.priority))
            self._prev_sched = prev
            rep.append((step, True, f"SCHED_FIFO|SCHED_RESET_ON_FORK priority {self.priority}"))
        except (OSError, AttributeError, ValueError) as exc:
            self._fail(rep, step, exc)

    def _fair_slice(self, rep: Report, step: str) -> None:
        if self._prev_sched is not None:
            rep.append((step, True, "not needed: SCHED_FIFO"))
            return
        try:
            _, prev = fair_slice_ns()
            got = set_fair_slice(int(round(self.fair_slice_us * 1000)))
            self._prev_slice_ns = prev
            rep.append((step, True, f"{got / 1000:.0f} us (was {prev / 1000:.0f} us)"))
        except (OSError, AttributeError, ValueError) as exc:
            self._fail(rep, step, exc)

    def _mlockall(self, rep: Report, step: str) -> None:
        ok, _ = self._libc_call(rep, step, "mlockall", MCL_CURRENT | MCL_FUTURE)
        if ok:
            self._locked = True
            rep.append((step, True, "MCL_CURRENT|MCL_FUTURE"))

    def _affinity(self, rep: Report, step: str) -> None:
        try:
            prev = os.sched_getaffinity(0)
            os.sched_setaffinity(0, self.cpus)
            self._prev_affinity = prev
            rep.append((step, True, f"cpus {self.cpus}"))
        except (OSError, AttributeError, ValueError) as exc:
            self._fail(rep, step, exc)

    def _timer_slack(self, rep: Report, step: str) -> None:
        prev = self._slack_before
        if prev is None:
            ok, prev = self._libc_call(rep, step, "prctl", PR_GET_TIMERSLACK, 0, 0, 0, 0, want_zero=False)
            if not ok:
                return
        ok, _ = self._libc_call(rep, step, "prctl", PR_SET_TIMERSLACK, ctypes.c_ulong(int(self.timer_slack_ns)),
                                0, 0, 0)
        if ok:
            self._prev_slack = prev if isinstance(prev, int) and prev > 0 else None
            rep.append((step, True, f"{self.timer_slack_ns} ns (was {prev} ns)"))

    def _dma_latency(self, rep: Report, step: str) -> None:
        if self._dma_fd is not None:
            rep.append((step, True, f"{self.dma_latency_us} us (already held)"))
            return
        try:
            fd = os.open(self.dma_latency_path, os.O_WRONLY)
        except OSError as exc:
            self._fail(rep, step, exc)
            return
        try:
            os.write(fd, int(self.dma_latency_us).to_bytes(4, sys.byteorder, signed=True))
        except OSError as exc:
            os.close(fd)
            self._fail(rep, step, exc)
            return
        self._dma_fd = fd
        rep.append((step, True, f"{self.dma_latency_us} us (held open)"))

    def _gc(self, rep: Report, step: str) -> None:
        try:
            self._gc_was_enabled = gc.isenabled()
            collected = gc.collect()
            gc.freeze()
            if self.gc_disable:
                gc.disable()
            self._gc_frozen = True
            rep.append((step, True, f"collected {collected}, froze {gc.get_freeze_count()} objects, "
                                    + ("gc disabled" if self.gc_disable else "gc on for objects made since")))
        except Exception as exc:  # pragma: no cover - gc calls do not fail in CPython
            self._fail(rep, step, exc)

    def _gil_switch(self, rep: Report, step: str) -> None:
        try:
            prev = sys.getswitchinterval()
            sys.setswitchinterval(self.gil_switch_s)
            self._prev_switch = prev
            rep.append((step, True, f"{sys.getswitchinterval() * 1e6:.0f} us (was {prev * 1e6:.0f} us)"))
        except (ValueError, TypeError) as exc:
            self._fail(rep, step, exc)

    # -- public ------------------------------------------------------------------------------------------
    def apply(self) -> Report:
        """Run every requested step; report the others ``ok, "not requested"``. Never raises."""
        rep: Report = []
        self._slack_before = None
        if self.timer_slack_ns is not None:   # read before SCHED_FIFO, which zeroes the slack of RT threads
            try:
                self._slack_before = self.libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)
            except Exception:
                self._slack_before = None
        steps = (("sched_fifo", self.priority is not None, self._sched_fifo),
                 ("fair_slice", self.fair_slice_us is not None, self._fair_slice),
                 ("mlockall", self.lock_memory, self._mlockall),
                 ("cpu_affinity", self.cpus is not None, self._affinity),
                 ("timer_slack", self.timer_slack_ns is not None, self._timer_slack),
                 ("cpu_dma_latency", self.dma_latency_us is not None, self._dma_latency),
                 ("gc_freeze", self.freeze_gc, self._gc),
                 ("gil_switch", self.gil_switch_s is not None, self._gil_switch))
        for step, requested, fn in steps:
            if not requested:
                rep.append((step, True, "not requested"))
                continue
            try:
                fn(rep, step)
            except Exception as exc:  # belt and braces: nothing fails the process
                self._fail(rep, step, exc)
        self.report = rep
        return rep

    def restore(self) -> Report:
        """Undo what apply() did (gc first); return [(step, ok, detail)]. Never raises."""
        rep: Report = []
        if self._prev_switch is not None:
            sys.setswitchinterval(self._prev_switch)
            rep.append(("gil_switch", True, f"{self._prev_switch * 1e6:.0f} us restored"))
            self._prev_switch = None
        if self._gc_frozen:
            gc.unfreeze()
            if self._gc_was_enabled:
                gc.enable()
            self._gc_frozen = False
            rep.append(("gc_freeze", True, "gc unfrozen" + (" and re-enabled" if self._gc_was_enabled else "")))
        if self._prev_slice_ns is not None:
            try:
                set_fair_slice(self._prev_slice_ns)
                rep.append(("fair_slice", True, f"{self._prev_slice_ns / 1000:.0f} us restored"))
            except OSError as exc:
                self._fail(rep, "fair_slice", exc)
            self._prev_slice_ns = None
        if self._prev_sched is not None:
            policy, prio = self._prev_sched
            try:
                os.sched_setscheduler(0, policy, os.sched_param(prio))
                rep.append(("sched_fifo", True, f"policy {policy} priority {prio} restored"))
            except OSError as exc:
                self._fail(rep, "sched_fifo", exc)
            self._prev_sched = None
        if self._locked:
            fn = getattr(self.libc, "munlockall", None)
            rc = fn() if fn is not None else -1
            rep.append(("mlockall", rc == 0, "munlockall" if rc == 0 else "munlockall failed"))
            self._locked = False
        if self._prev_affinity is not None:
            try:
                os.sched_setaffinity(0, self._prev_affinity)
                rep.append(("cpu_affinity", True, f"cpus {sorted(self._prev_affinity)} restored"))
            except OSError as exc:
                self._fail(rep, "cpu_affinity", exc)
            self._prev_affinity = None
        if self._dma_fd is not None:
            try:
                os.close(self._dma_fd)
                rep.append(("cpu_dma_latency", True, "released"))
            except OSError as exc:
                self._fail(rep, "cpu_dma_latency", exc)
            self._dma_fd = None
        if self._prev_slack is not None:
            try:
                self.libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(self._prev_slack), 0, 0, 0)
                rep.append(("timer_slack", True, f"{self._prev_slack} ns restored"))
            except Exception as exc:
                self._fail(rep, "timer_slack", exc)
            self._prev_slack = None
        return rep


def promote_helper_threads(priority: int | None) -> Report:
    """SCHED_FIFO ``priority`` for every other Python thread of the process (telemetry publisher, event-log
    writer, configuration check), set through each thread's native id. Why: such a thread holding the GIL
    while the machine's ordinary load preempts it keeps a waiting SCHED_FIFO loop thread blocked for a
    scheduler time slice (priority inversion through the GIL; the switch interval only helps once the
    holder runs). Give them a priority below the loop's: they then always run when runnable, release the
    GIL within the switch interval, and never preempt the loop. None or 0: not requested. Returns
    [("helper_threads", ok, detail)]. Call after the threads have started. Not RT-safe (set-up)."""
    import threading

    step = "helper_threads"
    if not priority:
        return [(step, True, "not requested")]
    me = threading.get_ident()
    done, failed = [], []
    for th in threading.enumerate():
        tid = getattr(th, "native_id", None)
        if th.ident == me or tid is None or not th.is_alive():
            continue
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO | RESET_ON_FORK, os.sched_param(priority))
            done.append(th.name)
        except (OSError, AttributeError, ValueError) as exc:
            failed.append(f"{th.name}: {type(exc).__name__}: {exc}")
    if failed:
        detail = f"SCHED_FIFO {priority} not applied to {', '.join(failed)} ({_HINTS['sched_fifo']})"
        log.warning("real-time set-up step %s: %s; continuing", step, detail)
        return [(step, False, detail)]
    return [(step, True, f"SCHED_FIFO {priority} for {', '.join(done) or 'no other thread'}")]


def apply_realtime(**kwargs) -> tuple[RealtimeSetup, Report]:
    """``RealtimeSetup(**kwargs)``, applied: returns (setup, report); call ``setup.restore()`` on stop."""
    setup = RealtimeSetup(**kwargs)
    return setup, setup.apply()


def format_report(report: Report) -> str:
    return "\n".join(f"  {'ok  ' if ok else 'FAIL'} {step:<13} {detail}" for step, ok, detail in report)
