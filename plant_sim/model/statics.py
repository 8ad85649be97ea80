"""Static load sharing of the two ropes (docs/method.md §2, Eq. 1-11)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StaticSharing:
    """Static rope tensions and the residual safety margin.

    T1s, T2s [N] (Eq. 3), eta_s [-] static imbalance (Eq. 4), kb [-] residual margin (Eq. 10).
    """

    T1s: float
    T2s: float
    eta_s: float
    kb: float


def static_sharing(ms: float, g: float, a: float, e: float, eta_max: float) -> StaticSharing:
    """Eq. 1-11. ms [kg], g [m/s^2], a [m] half spacing of the suspension points, e [m] signed
    eccentricity (positive toward rope 1), eta_max [-]. Raises ValueError for |e| >= a or
    |eta_s| >= eta_max (no admissible margin). Not RT-safe (validation)."""
    if ms <= 0.0:
        raise ValueError(f"conveyance.ms = {ms} kg: must be > 0")
    if a <= 0.0:
        raise ValueError(f"geometry.a = {a} m: must be > 0")
    if abs(e) >= a:
        raise ValueError(f"geometry.e = {e} m: |e| must be < a = {a} m (Eq. 5)")
    W = ms * g
    # Eq. 3: T1s = (ms g/2)(1 + e/a), T2s = (ms g/2)(1 - e/a)
    T1s = 0.5 * W * (1.0 + e / a)
    T2s = 0.5 * W * (1.0 - e / a)
    # Eq. 4: eta_s = (T1s - T2s)/(T1s + T2s) = e/a
    eta_s = e / a
    # Eq. 10: kb = eta_max - |eta_s|
    kb = eta_max - abs(eta_s)
    if kb <= 0.0:
        raise ValueError(
            f"geometry.e = {e} m gives |eta_s| = {abs(eta_s):.4g} >= eta_max = {eta_max}: no residual margin (Eq. 10)")
    return StaticSharing(T1s=T1s, T2s=T2s, eta_s=eta_s, kb=kb)
