"""Verlet neighbour lists for collisions, built over a cell grid (no N^2 loop).

Only atoms that take part in some collision rule enter the grid. A pair enters
an atom's list when it is within 2 + skin and the scene's collision rules allow
it; the list is rebuilt when any atom has moved more than skin / 2 since the
last build, so no contact closer than 2 is ever missed.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .model import RULE_ALL, RULE_EXCEPT_BONDED, RULE_NONE

# meta array layout (int64): the list's bookkeeping, shared with the run loop
META_VALID = 0  # 1 when the list matches x_ref
META_BUILDS = 1  # how many times the list was built
META_USED = 2  # entries used in nbr_idx
META_NEED = 3  # entries a failed build needed (capacity overflow)
META_FCACHE = 4  # 1 when the integrator's cached impulses match the current positions
META_EVALS = 5  # force evaluations done (for cost accounting)
META_SIZE = 6


@njit(cache=True, inline="always")
def csr_contains(start, other, i, k):
    """True when k is in the sorted CSR row i."""
    lo = start[i]
    hi = start[i + 1]
    while lo < hi:
        mid = (lo + hi) // 2
        v = other[mid]
        if v < k:
            lo = mid + 1
        elif v > k:
            hi = mid
        else:
            return True
    return False


@njit(cache=True)
def pair_allowed(i, k, group, group_index, rule, self_gap, bond_start, bond_other, pair_start, pair_other):
    """The scene's collision rules for atoms i != k (symmetric in i, k)."""
    gi = group[i]
    gk = group[k]
    r = rule[gi, gk]
    if r != RULE_NONE:
        ok = True
        if gi == gk:
            gap = group_index[i] - group_index[k]
            if gap < 0:
                gap = -gap
            if gap < self_gap[gi]:
                ok = False
        if ok and r == RULE_EXCEPT_BONDED and csr_contains(bond_start, bond_other, i, k):
            ok = False
        if ok:
            return True
    if pair_start[-1] > 0:
        return csr_contains(pair_start, pair_other, i, k)
    return False


@njit(cache=True)
def needs_rebuild(x, x_ref, members, skin, meta):
    """True when the list is invalid or some member moved more than skin/2 since the build."""
    if meta[META_VALID] == 0:
        return True
    lim = 0.25 * skin * skin
    for a in range(members.shape[0]):
        i = members[a]
        dx = x[i, 0] - x_ref[i, 0]
        dy = x[i, 1] - x_ref[i, 1]
        dz = x[i, 2] - x_ref[i, 2]
        if dx * dx + dy * dy + dz * dz > lim:
            return True
    return False


@njit(cache=True)
def build(x, members, cutoff, group, group_index, rule, self_gap, bond_start, bond_other,
          pair_start, pair_other, x_ref, nbr_start, nbr_idx, meta, order, keys, cell):
    """Build the full (both directions) Verlet list of the member atoms.

    Returns False when nbr_idx is too small (meta[META_NEED] tells the size).
    order, keys, cell are scratch arrays of len(members) (int64, int64, (M, 3) int64).
    """
    n = x.shape[0]
    m = members.shape[0]
    meta[META_VALID] = 0
    nbr_start[:] = 0
    if m == 0:
        meta[META_USED] = 0
        meta[META_VALID] = 1
        meta[META_BUILDS] += 1
        return True
    lo = np.empty(3)
    hi = np.empty(3)
    for d in range(3):
        lo[d] = np.inf
        hi[d] = -np.inf
    for a in range(m):
        i = members[a]
        for d in range(3):
            v = x[i, d]
            if v < lo[d]:
                lo[d] = v
            if v > hi[d]:
                hi[d] = v
    cs = cutoff
    # keep the cell count representable: grow cells for very sparse scenes
    while True:
        dims0 = np.int64((hi[0] - lo[0]) / cs) + 1
        dims1 = np.int64((hi[1] - lo[1]) / cs) + 1
        dims2 = np.int64((hi[2] - lo[2]) / cs) + 1
        if float(dims0) * float(dims1) * float(dims2) < 4.0e18:
            break
        cs *= 2.0
    for a in range(m):
        i = members[a]
        c0 = np.int64((x[i, 0] - lo[0]) / cs)
        c1 = np.int64((x[i, 1] - lo[1]) / cs)
        c2 = np.int64((x[i, 2] - lo[2]) / cs)
        if c0 >= dims0:
            c0 = dims0 - 1
        if c1 >= dims1:
            c1 = dims1 - 1
        if c2 >= dims2:
            c2 = dims2 - 1
        cell[a, 0] = c0
        cell[a, 1] = c1
        cell[a, 2] = c2
        keys[a] = (c0 * dims1 + c1) * dims2 + c2
    order[:] = np.argsort(keys, kind="mergesort")
    skeys = keys[order]
    lim = cutoff * cutoff
    cap = nbr_idx.shape[0]
    used = 0
    has_pairs = pair_start[n] > 0
    nxt = 0  # next atom whose row start is still to be written
    for a in range(m):  # members are in ascending atom order: rows form a CSR over all atoms
        i = members[a]
        while nxt <= i:
            nbr_start[nxt] = used
            nxt += 1
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2]
        gi = group[i]
        gxi = group_index[i]
        gap_i = self_gap[gi]
        z_lo = max(cell[a, 2] - 1, 0)
        z_hi = min(cell[a, 2] + 1, dims2 - 1)
        for o0 in range(-1, 2):
            q0 = cell[a, 0] + o0
            if q0 < 0 or q0 >= dims0:
                continue
            for o1 in range(-1, 2):
                q1 = cell[a, 1] + o1
                if q1 < 0 or q1 >= dims1:
                    continue
                # the three cells along z of one (q0, q1) column are contiguous in key order
                base = (q0 * dims1 + q1) * dims2
                s = np.searchsorted(skeys, base + z_lo)
                key_hi = base + z_hi
                while s < m and skeys[s] <= key_hi:
                    k = members[order[s]]
                    s += 1
                    if k == i:
                        continue
                    dx = x[k, 0] - xi0
                    dy = x[k, 1] - xi1
                    dz = x[k, 2] - xi2
                    if dx * dx + dy * dy + dz * dz > lim:
                        continue
                    # pair_allowed(), written out: a call per candidate costs more than the test
                    gk = group[k]
                    r = rule[gi, gk]
                    ok = False
                    if r != RULE_NONE:
                        ok = True
                        if gi == gk:
                            gap = group_index[k] - gxi
                            if gap < 0:
                                gap = -gap
                            if gap < gap_i:
                                ok = False
                        if ok and r == RULE_EXCEPT_BONDED:
                            lo_b = bond_start[i]
                            hi_b = bond_start[i + 1]
                            while lo_b < hi_b:
                                mid = (lo_b + hi_b) // 2
                                if bond_other[mid] < k:
                                    lo_b = mid + 1
                                elif bond_other[mid] > k:
                                    hi_b = mid
                                else:
                                    ok = False
                                    break
                    if not ok and has_pairs:
                        lo_b = pair_start[i]
                        hi_b = pair_start[i + 1]
                        while lo_b < hi_b:
                            mid = (lo_b + hi_b) // 2
                            if pair_other[mid] < k:
                                lo_b = mid + 1
                            elif pair_other[mid] > k:
                                hi_b = mid
                            else:
                                ok = True
                                break
                    if not ok:
                        continue
                    if used < cap:
                        nbr_idx[used] = k
                    used += 1
    while nxt <= n:
        nbr_start[nxt] = used
        nxt += 1
    if used > cap:
        meta[META_NEED] = used
        return False
    for i in range(n):
        for d in range(3):
            x_ref[i, d] = x[i, d]
    meta[META_USED] = used
    meta[META_VALID] = 1
    meta[META_BUILDS] += 1
    return True
