"""The recorded 10 ms time series of a run (`series/<case>__<strategy>.npz`): loading, channel checks and
the stage switches. Not RT-safe (file I/O, offline rendering)."""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np


def load_series(out_dir: Path, key: str, notes: list):
    """Series dict of run `key` ('case/strategy') or None (missing or unreadable: a note is recorded)."""
    p = out_dir / "series" / (key.replace("/", "__") + ".npz")
    if not p.is_file():
        return None
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        notes.append(f"series {p.name} unreadable ({type(exc).__name__}); its curves are left out")
        return None
    if "t" not in data:
        notes.append(f"series {p.name} has no time channel 't'; its curves are left out")
        return None
    return data


def has_channels(d, *keys) -> bool:
    """True when series `d` exists and every channel in `keys` has one sample per time point."""
    return d is not None and all(k in d and np.size(d[k]) == np.size(d["t"]) for k in keys)


def stage_times(d) -> list[float]:
    """Times of the stage switches (from the 'stage' channel)."""
    if not has_channels(d, "stage"):
        return []
    st = np.asarray(d["stage"])
    idx = np.nonzero(np.diff(st) != 0)[0] + 1
    return [float(d["t"][i]) for i in idx]


