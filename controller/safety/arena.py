"""State arenas: the per-period state of the service's checks, interlock and filters in one float64 and one
int64 array, so that a period crosses from Python into compiled code once (controller/service/update_kernel.py)
with a handful of array arguments instead of one per state vector.

Each component keeps its state in small numpy vectors (``_state()``: the arrays in a fixed order) and reads
and writes it only through them; its public attributes are properties over them (``float_field``,
``int_field``). Standing alone, a component owns its vectors; ``pack`` moves the vectors of several
components into one float64 and one int64 arena, hands each component views of its place (``_bind``, same
order and shapes) and returns the layout the kernels slice them by: row j = [offset, size, shape...] of the
j-th array in the order given, offsets into the arena of its dtype. Not RT-safe (start-up); the properties
are RT-safe but not meant for the loop's hot path (each one is a numpy item access).
"""
from __future__ import annotations

__all__ = ["pack", "float_field", "int_field", "set_vectors", "MAX_DIMS"]

#: the most dimensions a packed array may have (the driver-lag bank's history is 3-D)
MAX_DIMS = 3


def set_vectors(obj, F, I=None) -> None:
    """The component's float vector ``_F`` (and int vector ``_I``) with the memoryviews its fields read
    (``_Fm``, ``_Im``: an item of a memoryview is a Python float or int in ~35 ns, of the numpy array in
    ~90 ns)."""
    obj._F, obj._Fm = F, memoryview(F)
    if I is not None:
        obj._I, obj._Im = I, memoryview(I)


def float_field(i: int, doc: str = "") -> property:
    """A float attribute stored at index i of the component's float vector ``_F`` (set_vectors)."""
    def get(self):
        return self._Fm[i]

    def put(self, v):
        self._F[i] = v
    return property(get, put, doc=doc)


def int_field(i: int, doc: str = "", table: tuple | None = None, flag: bool = False) -> property:
    """An integer attribute stored at index i of the component's int vector ``_I`` (set_vectors): the int,
    ``table[code]`` (an enum member by code), or with ``flag`` a bool (code != 0). Each getter is one
    subscript of the memoryview, the cheapest read from Python."""
    if table is not None:
        def get(self):
            return table[self._Im[i]]
    elif flag:
        def get(self):
            return self._Im[i] != 0
    else:
        def get(self):
            return self._Im[i]

    def put(self, v):
        self._I[i] = int(v)
    return property(get, put, doc=doc)


def pack(components) -> tuple:
    """Move the state vectors of ``components`` (each with ``_state()`` and ``_bind(views)``) into one
    float64 and one int64 arena; returns (F, I, layout), layout[j] = [offset, size, d0, d1, d2] of the
    j-th array over all components in order (its own dtype's arena). The values are copied; each
    component then works on its views. Not RT-safe."""
    import numpy as np

    arrays = [a for c in components for a in c._state()]
    for a in arrays:
        if a.dtype not in (np.float64, np.int64) or a.ndim > MAX_DIMS:
            raise ValueError(f"state arena: arrays are float64 or int64 with at most {MAX_DIMS} dimensions, "
                             f"got {a.dtype} of shape {a.shape}")
    layout = np.zeros((len(arrays), 2 + MAX_DIMS), dtype=np.int64)
    size = {np.float64: 0, np.int64: 0}
    for j, a in enumerate(arrays):
        kind = a.dtype.type
        layout[j, 0], layout[j, 1] = size[kind], a.size
        layout[j, 2:2 + a.ndim] = a.shape
        size[kind] += a.size
    F = np.zeros(max(1, size[np.float64]))
    I = np.zeros(max(1, size[np.int64]), dtype=np.int64)
    j = 0
    for c in components:
        views = []
        for a in c._state():
            arena = F if a.dtype == np.float64 else I
            o, n = int(layout[j, 0]), int(layout[j, 1])
            v = arena[o:o + n].reshape(a.shape)
            v[...] = a
            views.append(v)
            j += 1
        c._bind(views)
    return F, I, layout
