"""OpenBLAS limited to one thread in this process: the observer's dense products go to BLAS (numba's
np.dot) and must never wake worker threads inside the control step (docs/observer.md, "Performance").
"""
from __future__ import annotations

_BLAS_SET = ("scipy_openblas_set_num_threads", "openblas_set_num_threads", "scipy_openblas_set_num_threads64_",
             "openblas_set_num_threads64_")
_BLAS_GET = ("scipy_openblas_get_num_threads", "openblas_get_num_threads", "scipy_openblas_get_num_threads64_",
             "openblas_get_num_threads64_")


def single_thread_blas() -> dict:
    """Limit every OpenBLAS loaded in this process (scipy's, which numba's np.dot calls, and numpy's) to
    one thread; returns {library path: threads after}. Measured: with the default pool OpenBLAS hands
    some of the step's small products (the transposed ones) to its worker threads (`exec_blas` in a
    perf profile), i.e. a cross-core wake-up of a non-real-time thread inside the control step. Process
    wide, which is what the real-time service wants. Linux (/proc/self/maps). Not RT-safe (call once at
    start-up)."""
    import ctypes

    import scipy.linalg.cython_blas  # noqa: F401  (the BLAS numba binds np.dot to must be loaded)

    done = {}
    try:
        with open("/proc/self/maps") as fh:
            paths = sorted({f[-1] for f in (ln.split() for ln in fh) if len(f) >= 6 and "openblas" in f[-1]
                            and ".so" in f[-1]})
    except OSError:
        return done
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        setter = next((getattr(lib, n) for n in _BLAS_SET if hasattr(lib, n)), None)
        getter = next((getattr(lib, n) for n in _BLAS_GET if hasattr(lib, n)), None)
        if setter is None:
            continue
        setter.argtypes = [ctypes.c_int]
        setter(1)
        done[path] = int(getter()) if getter is not None else 1
    return done
