"""The force laws of the paper as numba kernels (Eq. 2-4), one kernel per law.

Every kernel returns *impulses per tick tau* as the paper defines them; the
integrators turn them into accelerations (impulse / tau). Kernels gather: each
atom sums its own bonds and contacts, so the result does not depend on thread
count, and fb(i, r, k) = -fb(k, r, i) holds bit for bit (c_i - c_k is exactly
-(c_k - c_i) in IEEE arithmetic).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from . import neighbors

LAW_NONLINEAR = 0
LAW_LINEAR = 1
COLLISION_DISTANCE = 2.0  # sum of the radii of two unit balls


@njit(cache=True, inline="always")
def bond_coefficient(d2, r, law):
    """Eq. 3 coefficient 1 - r^2/|d|^2 (nonlinear, no square root) or 1 - r/|d| (linear)."""
    if law == LAW_NONLINEAR:
        return 1.0 - r * r / d2
    return 1.0 - r / np.sqrt(d2)


@njit(cache=True)
def add_bond_impulses(x, bond_start, bond_other, bond_rest, bond_law, out):
    """out[i] += sum over bonds of i of fb(i, r, k) = (c_k - c_i)(1 - r^2/|c_k - c_i|^2) (Eq. 3)."""
    n = x.shape[0]
    for i in range(n):
        ax = 0.0
        ay = 0.0
        az = 0.0
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2]
        for e in range(bond_start[i], bond_start[i + 1]):
            k = bond_other[e]
            dx = x[k, 0] - xi0
            dy = x[k, 1] - xi1
            dz = x[k, 2] - xi2
            d2 = dx * dx + dy * dy + dz * dz
            c = bond_coefficient(d2, bond_rest[e], bond_law[e])
            ax += c * dx
            ay += c * dy
            az += c * dz
        out[i, 0] += ax
        out[i, 1] += ay
        out[i, 2] += az


@njit(cache=True)
def add_collision_impulses(x, nbr_start, nbr_idx, out):
    """out[i] += sum over contacts of fc(i, k) = min{0, fb(i, 2, k)} (Eq. 4).

    nbr_idx lists, per atom, the candidate partners it may collide with (a
    Verlet list); only pairs closer than 2 push.
    """
    n = x.shape[0]
    lim = COLLISION_DISTANCE * COLLISION_DISTANCE
    for i in range(n):
        s = nbr_start[i]
        e = nbr_start[i + 1]
        if s == e:
            continue
        ax = 0.0
        ay = 0.0
        az = 0.0
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2]
        for p in range(s, e):
            k = nbr_idx[p]
            dx = x[k, 0] - xi0
            dy = x[k, 1] - xi1
            dz = x[k, 2] - xi2
            d2 = dx * dx + dy * dy + dz * dz
            if d2 < lim:
                c = 1.0 - lim / d2
                ax += c * dx
                ay += c * dy
                az += c * dz
        out[i, 0] += ax
        out[i, 1] += ay
        out[i, 2] += az


@njit(cache=True)
def count_contacts(x, nbr_start, nbr_idx):
    """Number of colliding pairs (|c_k - c_i| < 2), each pair counted once."""
    n = x.shape[0]
    lim = COLLISION_DISTANCE * COLLISION_DISTANCE
    c = 0
    for i in range(n):
        for p in range(nbr_start[i], nbr_start[i + 1]):
            k = nbr_idx[p]
            if k > i:
                dx = x[k, 0] - x[i, 0]
                dy = x[k, 1] - x[i, 1]
                dz = x[k, 2] - x[i, 2]
                if dx * dx + dy * dy + dz * dz < lim:
                    c += 1
    return c


def damping_impulse(v: np.ndarray, damping: np.ndarray) -> np.ndarray:
    """fd(i, m) = -m v_i (Eq. 2). Integrators apply it inline; this is for callers."""
    return -damping[:, None] * v


# The "system" tuple bundles what a force evaluation needs (numba passes it as
# one heterogeneous tuple; see world.World for how it is built):
#   0 bond_start 1 bond_other 2 bond_rest 3 bond_law
#   4 members 5 skin 6 cutoff 7 group 8 group_index 9 rule 10 self_gap
#   11 pair_start 12 pair_other 13 x_ref 14 nbr_start 15 nbr_idx 16 meta
#   17 order 18 keys 19 cell
@njit(cache=True)
def evaluate(x, system, out):
    """out = total impulse per tick on every atom from bonds and collisions (Eq. 3 + 4).

    Keeps the Verlet list valid first. Returns False if the list needs more
    capacity (the caller grows it and retries the step).
    """
    meta = system[16]
    if neighbors.needs_rebuild(x, system[13], system[4], system[5], meta):
        if not neighbors.build(x, system[4], system[6], system[7], system[8], system[9], system[10],
                               system[0], system[1], system[11], system[12], system[13], system[14],
                               system[15], meta, system[17], system[18], system[19]):
            return False
    out[:, :] = 0.0
    add_bond_impulses(x, system[0], system[1], system[2], system[3], out)
    add_collision_impulses(x, system[14], system[15], out)
    meta[neighbors.META_EVALS] += 1
    return True
