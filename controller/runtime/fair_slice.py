"""The loop thread's time slice under the kernel's fair scheduler (EEVDF), an unprivileged request.

Why: without SCHED_FIFO (no CAP_SYS_NICE, no RLIMIT_RTPRIO) the loop thread is one SCHED_OTHER task among
the machine's others. EEVDF (Linux >= 6.6) runs the eligible task with the earliest *virtual deadline*,
vruntime + slice; with the default slice (~3 ms) a busy process that just started its slice keeps the CPU
while the woken loop waits, period after period. A task may ask for a shorter slice (Linux >= 6.12:
``sched_setattr`` with ``sched_runtime`` for a fair policy, 0.1-100 ms, no privilege needed): its
deadline then comes earlier, so its wake-up preempts a busy task at once, and it gets no more CPU than
its weight allows (fairness is unchanged; only latency is traded). Measured in docs/runtime.md
("Under load"): a 300 us slice cut the worst wake-up delay of a 2 ms periodic task beside four busy
processes on two cores from 58-82 ms to 18-29 ms.

``set_fair_slice(ns)`` requests the slice for the calling thread and reads it back (``sched_getattr``):
a kernel without custom slices reports its own slice, which the caller reports. ``ns`` 0 asks for the
kernel's default again. Linux only; not RT-safe (set-up).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import platform

__all__ = ["SchedAttr", "set_fair_slice", "fair_slice_ns"]

#: sched_setattr / sched_getattr syscall numbers by machine (glibc has no wrappers)
_NR = {"x86_64": (314, 315), "aarch64": (274, 275), "armv7l": (380, 381), "armv6l": (380, 381),
       "i686": (351, 352), "riscv64": (274, 275), "ppc64le": (355, 356), "s390x": (345, 346)}
_FAIR = (0, 3)   # SCHED_OTHER, SCHED_BATCH: the policies a slice request applies to


class SchedAttr(ctypes.Structure):
    """struct sched_attr (include/uapi/linux/sched/types.h, SCHED_ATTR_SIZE_VER1 = 56 bytes)."""

    _fields_ = [("size", ctypes.c_uint32), ("sched_policy", ctypes.c_uint32), ("sched_flags", ctypes.c_uint64),
                ("sched_nice", ctypes.c_int32), ("sched_priority", ctypes.c_uint32),
                ("sched_runtime", ctypes.c_uint64), ("sched_deadline", ctypes.c_uint64),
                ("sched_period", ctypes.c_uint64), ("sched_util_min", ctypes.c_uint32),
                ("sched_util_max", ctypes.c_uint32)]


def _libc():
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


def _numbers() -> tuple[int, int]:
    nr = _NR.get(platform.machine())
    if nr is None:
        raise OSError(f"sched_setattr: syscall number unknown on {platform.machine()!r}")
    return nr


def _get(libc, nr_get: int) -> SchedAttr:
    attr = SchedAttr()
    if libc.syscall(nr_get, 0, ctypes.byref(attr), ctypes.sizeof(SchedAttr), 0) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"sched_getattr: {os.strerror(err)}")
    return attr


def fair_slice_ns(libc=None) -> tuple[int, int]:
    """(policy, slice [ns]) of the calling thread as the kernel reports them; a kernel without custom
    slices reports 0 for a fair policy."""
    libc = libc or _libc()
    attr = _get(libc, _numbers()[1])
    return int(attr.sched_policy), int(attr.sched_runtime)


def set_fair_slice(ns: int, libc=None) -> int:
    """Request a fair-scheduler slice of ``ns`` [ns] for the calling thread (its policy and nice value
    kept); returns the slice the kernel then reports. OSError when the thread is not under a fair
    policy, the kernel refuses (EINVAL outside 0.1-100 ms) or the syscall is not available."""
    libc = libc or _libc()
    nr_set, nr_get = _numbers()
    attr = _get(libc, nr_get)
    if attr.sched_policy not in _FAIR:
        raise OSError(f"policy {attr.sched_policy} is not a fair one (SCHED_OTHER/SCHED_BATCH): no slice to set")
    attr.size = ctypes.sizeof(SchedAttr)
    attr.sched_flags = 0
    attr.sched_runtime = int(ns)
    attr.sched_deadline = attr.sched_period = 0
    if libc.syscall(nr_set, 0, ctypes.byref(attr), 0) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"sched_setattr(sched_runtime={int(ns)}): {os.strerror(err)}")
    return int(_get(libc, nr_get).sched_runtime)
