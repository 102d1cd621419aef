"""The brute-force cost beside the engine's: every declared pair evaluated every step (N^2 / 2)."""
from __future__ import annotations

import time

import numpy as np
from numba import njit

from atom_previz.engine.laws import contact_coefficient


@njit(cache=True)
def all_pairs_impulses(x, out):
    """Eq. 4 (laws.contact_coefficient) over every pair i < k (as `collisions: all` declares them), scattered."""
    n = x.shape[0]
    for i in range(n):
        out[i, 0] = 0.0
        out[i, 1] = 0.0
        out[i, 2] = 0.0
    for i in range(n):
        for k in range(i + 1, n):
            dx = x[k, 0] - x[i, 0]
            dy = x[k, 1] - x[i, 1]
            dz = x[k, 2] - x[i, 2]
            c = contact_coefficient(dx * dx + dy * dy + dz * dz)
            out[i, 0] += c * dx
            out[i, 1] += c * dy
            out[i, 2] += c * dz
            out[k, 0] -= c * dx
            out[k, 1] -= c * dy
            out[k, 2] -= c * dz


def seconds_per_step(x: np.ndarray, steps: int = 3) -> float:
    out = np.zeros_like(x)
    all_pairs_impulses(x[:8].copy(), out[:8])
    best = float("inf")
    for _ in range(steps):
        t = time.perf_counter()
        all_pairs_impulses(x, out)
        best = min(best, time.perf_counter() - t)
    return best
