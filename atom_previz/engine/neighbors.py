"""Verlet neighbour lists for collisions, built over a cell grid (no N^2 loop).

Only atoms that take part in some collision rule (the "members") enter the
grid. A pair enters an atom's list when it is within 2 + skin and the scene's
collision rules allow it; the list is rebuilt when any member has moved more
than skin / 2 since the last build, so no contact closer than 2 is ever missed.

Layout (no per-step allocation, a per-atom gather downstream):
  * the grid is a counting sort of the members by cell (cell_start: CSR over
    cells, cell_atoms: member atoms in cell order, ascending within a cell);
  * the list is one fixed-width row per atom, nbr[i, :nbr_n[i]] (int32),
    sorted by atom index. Sorted rows make every force sum independent of the
    grid, the skin, the build moment and the thread count: the contact sum of
    atom i always runs over its partners k in ascending order.
The parallel build fills full rows per atom (each atom writes only its own row:
the gather). The serial grid build writes only their upper half (partners
k > i), which is all the serial step reads (upper_pairs, meta[META_HALF]).
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from .data import Bonds, CellGrid, CollisionRules, VerletList
from .jit import with_globals
from .laws import (COLLIDES, COLLISION_DISTANCE, NEVER, RULE_NONE, UNLESS_BONDED, collision_allowed, list_cutoff,
                   rule_verdict)

# meta array layout (int64): the list's bookkeeping, shared with the run loop
META_VALID = 0  # 1 when the list is valid for the current positions (no member moved > skin/2)
META_BUILDS = 1  # how many times the list was built
META_USED = 2  # entries used in the list (sum of row lengths)
META_NEED = 3  # row width a failed build needed (capacity overflow)
META_EVALS = 4  # force evaluations done: the list's clock (auto_skin's steps since a build; cost accounting)
META_NCELLS = 5  # cells in the grid of the last build
META_PAIRS = 6  # pairs (i < k) in the upper half of the rows (upper_pairs, after every build)
META_BUILT_AT = 7  # META_EVALS at the last build (auto_skin)
META_HALF = 8  # 1: the rows hold only their upper half, partners k > i (the grid builds); 0: full rows
META_GAP = 9  # the largest k - i of the pairs upper_pairs wrote (how far back a block's incoming pairs start)
META_SIZE = 10

# FixedAtoms.meta layout (int64): the moving-fixed contact list's bookkeeping (build_fixed)
FIXED_PAIRS = 0  # contact candidates (i moving, k fixed) in FixedAtoms.pairs
FIXED_NEED = 1  # > 0: the pairs' capacity a failed build needed (the caller grows them)
FIXED_BINNED = 2  # 1 when FixedAtoms.cells bins the fixed atoms' current positions (bin_fixed)
FIXED_SIZE = 3

# grid array layout (float64): the geometry of the last binning (bin_members), then the build's settings
GRID_LO = 0  # grid[GRID_LO:GRID_LO + 3]: the lower corner of the cells
GRID_CELL = 3  # the side of a cell
GRID_DIMS = 4  # grid[GRID_DIMS:GRID_DIMS + 3]: the cells along x, y, z
GRID_CUTOFF = 7  # the cutoff (2 + skin) the next build lists pairs within
GRID_AUTO = 8  # > 0: `skin: auto`, the cutoff is chosen at each build (auto_skin)
GRID_SIZE = 9

# `skin: auto`: skin = clamp(AUTO_SKIN_GAIN * sqrt(u), AUTO_SKIN_MIN, AUTO_SKIN_MAX), u the largest
# displacement per step since the last build. A longer skin means rarer builds but more pairs every
# step; the balance of the two goes as sqrt(u) (docs/performance.md: the gain fitted on the bench chain)
AUTO_SKIN_GAIN = 4.0
AUTO_SKIN_MIN = 0.15
AUTO_SKIN_MAX = 0.5


def cell_capacity(n_members: int) -> int:
    """Cells the grid may use (the cell size grows for sparse scenes to stay within it): one per member
    (4 bytes each), so only a scene sparser than one member per cell of side cutoff gets bigger cells."""
    return max(n_members, 4096)


@njit(cache=True, inline="always")
def margin_allowance(near2):
    """The squared displacement an atom may make after a build before its list can miss a contact.

    near2: the squared distance to its nearest allowed partner left out of its row. The gap to contact,
    sqrt(near2) - COLLISION_DISTANCE, is shared by the two atoms: each may move half of it (the factor
    shaves off rounding). inf when no partner was left out."""
    margin = np.sqrt(near2) - COLLISION_DISTANCE
    return 0.25 * margin * margin * (1.0 - 1e-12) if margin < np.inf else np.inf


@njit(cache=True)
def pair_allowed(i, k, group, group_index, rule, self_gap, bond_start, bond_other, pair_start, pair_other):
    """The scene's collision rules for atoms i != k (symmetric in i, k)."""
    gi = group[i]
    verdict = rule_verdict(rule[gi, group[k]], gi == group[k], abs(group_index[k] - group_index[i]), self_gap[gi])
    return collision_allowed(verdict, i, k, bond_start, bond_other, pair_start, pair_other, pair_start[-1] > 0)


@njit(cache=True)
def plain_rules(rule, self_gap, has_pairs):
    """True when every pair of distinct members may collide by the group rules (no group pair left out,
    no self gap above 1, no declared pairs): then every candidate beyond the cutoff may set a margin,
    tested without a branch (a cheaper build: docs/performance.md). Bonded partners beyond the cutoff count then too:
    a margin may err small, never large."""
    if has_pairs:
        return False
    for g in range(rule.shape[0]):
        if self_gap[g] > 1:
            return False
        for h in range(rule.shape[1]):
            if rule[g, h] == RULE_NONE:
                return False
    return True


@njit(cache=True)
def moved(x, x_ref, members):
    """(largest squared displacement of a member since the build, smallest x_ref[:, 3] (a member's squared
    allowance), members beyond their allowance): one pass for auto_skin, reach and the serial loop."""
    d2 = 0.0
    h2 = np.inf
    beyond = 0
    for a in range(members.shape[0]):
        i = members[a]
        dx = x[i, 0] - x_ref[i, 0]
        dy = x[i, 1] - x_ref[i, 1]
        dz = x[i, 2] - x_ref[i, 2]
        e2 = dx * dx + dy * dy + dz * dz
        d2 = max(d2, e2)
        h2 = min(h2, x_ref[i, 3])
        beyond += 0 if e2 <= x_ref[i, 3] else 1
    return d2, h2, beyond


@njit(cache=True)
def beyond(x, x_ref, n=-1):
    """How many atoms moved farther than their allowance x_ref[:, 3] since the build: the run loop's margin
    check (world._run_inplace). Over all atoms, through flat views: a loop that vectorises (moved's float
    maximum and member indices keep it scalar). Atoms outside every collision
    rule hold inf there (World sets it; builds write members only), so they never count. n: the first n atoms
    only (the moving ones, data.FixedAtoms; default all)."""
    xf = x.reshape(-1)
    rf = x_ref.reshape(-1)
    c = 0
    for i in range(x.shape[0] if n < 0 else n):
        dx = xf[3 * i] - rf[4 * i]
        dy = xf[3 * i + 1] - rf[4 * i + 1]
        dz = xf[3 * i + 2] - rf[4 * i + 2]
        c += 0 if dx * dx + dy * dy + dz * dz <= rf[4 * i + 3] else 1
    return c


@njit(cache=True)
def auto_skin(x, x_ref, members, meta, grid):
    """`skin: auto`: set grid[GRID_CUTOFF] for the coming build from how fast the members moved since the
    last one (the largest displacement over the steps between); keeps the cutoff when no step was taken."""
    steps = meta[META_EVALS] - meta[META_BUILT_AT]
    meta[META_BUILT_AT] = meta[META_EVALS]
    if meta[META_BUILDS] == 0 or steps <= 0:
        return
    skin = AUTO_SKIN_GAIN * np.sqrt(np.sqrt(moved(x, x_ref, members)[0]) / steps)
    grid[GRID_CUTOFF] = list_cutoff(min(max(skin, AUTO_SKIN_MIN), AUTO_SKIN_MAX))  # (NaN: the minimum)


@njit(cache=True)
def reach(x, v, x_ref, members, n):
    """(d, hmin, vmax2, xabs): the largest displacement of a member since the build, the smallest
    displacement a member may make (sqrt of min x_ref[:, 3]), the largest squared speed and the largest
    absolute coordinate of the first n atoms (the moving ones: for the serial loop's displacement bound,
    world._run_inplace)."""
    d2, h2, _ = moved(x, x_ref, members)
    q = 0.0
    xabs = 0.0
    for i in range(n):
        q = max(q, v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2])
        xabs = max(xabs, max(abs(x[i, 0]), max(abs(x[i, 1]), abs(x[i, 2]))))
    return np.sqrt(d2), np.sqrt(h2), q, xabs


@njit(cache=True)
def needs_rebuild(x, x_ref, members, meta):
    """True when the list is invalid or some member moved farther than its margin since the build.

    x_ref[i, :3] is atom i's position at the build and x_ref[i, 3] the square of
    the displacement it may make before the list can miss a contact: half its
    margin, which is at least skin/2 (see build).
    """
    if meta[META_VALID] == 0:
        return True
    for a in range(members.shape[0]):
        i = members[a]
        dx = x[i, 0] - x_ref[i, 0]
        dy = x[i, 1] - x_ref[i, 1]
        dz = x[i, 2] - x_ref[i, 2]
        if dx * dx + dy * dy + dz * dz > x_ref[i, 3]:
            return True
    return False


@njit(cache=True)
def bin_members(x, members, cutoff, cell_start, cell_atoms, grid):
    """Counting sort of the members into cubic cells of side >= cutoff.

    grid receives the lower corner, the cell size and the cells per axis (GRID_LO, GRID_CELL, GRID_DIMS).
    Returns the number of cells used (<= len(cell_start) - 1).
    """
    m = members.shape[0]
    lo0 = np.inf
    lo1 = np.inf
    lo2 = np.inf
    hi0 = -np.inf
    hi1 = -np.inf
    hi2 = -np.inf
    for a in range(m):
        i = members[a]
        lo0 = min(lo0, x[i, 0])
        lo1 = min(lo1, x[i, 1])
        lo2 = min(lo2, x[i, 2])
        hi0 = max(hi0, x[i, 0])
        hi1 = max(hi1, x[i, 1])
        hi2 = max(hi2, x[i, 2])
    cap = cell_start.shape[0] - 1
    cs = cutoff
    e0 = hi0 - lo0
    e1 = hi1 - lo1
    e2 = hi2 - lo2
    if e0 < 1e300 and e1 < 1e300 and e2 < 1e300:
        while True:  # grow the cells of sparse scenes until the grid fits the capacity (in floats: no overflow)
            f0 = np.floor(e0 / cs) + 1.0
            f1 = np.floor(e1 / cs) + 1.0
            f2 = np.floor(e2 / cs) + 1.0
            if f0 * f1 * f2 <= cap:
                break
            cs *= 1.2599210498948732  # 2 ** (1/3): at most twice fewer cells per round
        d0 = np.int64(f0)
        d1 = np.int64(f1)
        d2 = np.int64(f2)
    else:  # non-finite or astronomically spread positions: one cell, still correct (the run's checks catch them)
        cs = np.inf
        d0 = np.int64(1)
        d1 = np.int64(1)
        d2 = np.int64(1)
    ncells = d0 * d1 * d2
    grid[GRID_LO] = lo0
    grid[GRID_LO + 1] = lo1
    grid[GRID_LO + 2] = lo2
    grid[GRID_CELL] = cs
    grid[GRID_DIMS] = d0
    grid[GRID_DIMS + 1] = d1
    grid[GRID_DIMS + 2] = d2
    for c in range(ncells + 1):
        cell_start[c] = 0
    for a in range(m):
        i = members[a]
        c = cell_key(x[i, 0], x[i, 1], x[i, 2], lo0, lo1, lo2, cs, d0, d1, d2)
        cell_start[c + 1] += 1
    for c in range(ncells):
        cell_start[c + 1] += cell_start[c]
    for a in range(m):  # members ascend, so each cell lists its atoms in ascending order
        i = members[a]
        c = cell_key(x[i, 0], x[i, 1], x[i, 2], lo0, lo1, lo2, cs, d0, d1, d2)
        cell_atoms[cell_start[c]] = i
        cell_start[c] += 1
    for c in range(ncells, 0, -1):
        cell_start[c] = cell_start[c - 1]
    cell_start[0] = 0
    return ncells


@njit(cache=True)
def cell_key(v0, v1, v2, lo0, lo1, lo2, cs, d0, d1, d2):
    """Row-major cell index of a point (z fastest)."""
    return (cell_coord(v0, lo0, cs, d0) * d1 + cell_coord(v1, lo1, cs, d1)) * d2 + cell_coord(v2, lo2, cs, d2)


@njit(cache=True)
def cell_coord(v, lo, cs, dims):
    """Cell coordinate of v along one axis, clamped to the grid."""
    c = np.int64((v - lo) / cs)
    if c >= dims:
        c = dims - 1
    if c < 0:
        c = 0
    return c






@njit(cache=True)
def commit_list(x, x_ref, meta, used, most, width):
    """End of a build: False (meta[META_NEED] = most) when a row outgrew width, else record the build
    positions in x_ref[:, :3] and mark the list valid."""
    if most > width:
        meta[META_NEED] = most
        return False
    for i in range(x.shape[0]):
        x_ref[i, 0] = x[i, 0]
        x_ref[i, 1] = x[i, 1]
        x_ref[i, 2] = x[i, 2]
    meta[META_USED] = used
    meta[META_VALID] = 1
    meta[META_BUILDS] += 1
    return True


@njit(cache=True)
def bin_fixed(x, fixed):
    """Bin the fixed members into fixed.cells (once: until their positions are set again, FIXED_BINNED)."""
    start, atoms, grid = fixed.cells
    bin_members(x, fixed.members, grid[GRID_CUTOFF], start, atoms, grid)
    fixed.meta[FIXED_BINNED] = 1




@njit(cache=True, inline="always")
def _face_bound(xi, lo, cs, c, dims, face):
    """Distance from xi to the far faces of the 3-cell block around cell c along one axis (inf at the grid's edge)."""
    if c >= 2:
        face = min(face, xi - (lo + (c - 1) * cs))
    if c + 2 < dims:
        face = min(face, lo + (c + 2) * cs - xi)
    return face

# --- the list builds: one cell walk, compiled three ways ------------------------------------------------
# WALK picks what a compiled copy of _walk does (a global bound in each copy, so numba prunes the other
# walks' code at compile time): one source for the cell walk, the distance test and the collision rule.
WALK_GATHER = 0  # every member from its whole 3x3x3 neighbourhood, writing only its own row (parallel)
WALK_HALF = 1  # every pair once, from the forward half of the neighbourhood, into the lower atom's row
WALK_FIXED = 2  # every moving member against the fixed members' static grid, into FixedAtoms.pairs
WALK = WALK_GATHER


def _walk(x, rules, bonds, cutoff, verlet, cells, fixed, upper):
    """The Verlet list of the member atoms over the cell grid `cells`; what it writes depends on WALK:

    - WALK_GATHER: each member's row, from its whole neighbourhood (each atom writes only its own row and
      margin, so it runs in parallel); upper=True keeps only the partners k > i, with the same margins.
    - WALK_HALF: the upper half of the gather's rows (partners k > i; same margins), serially with half the
      distance tests: each pair of atoms in neighbouring cells is examined once (the own cell for k > i, and
      13 of the 26 neighbour cells) and written into the lower atom's row; rows are sets of partners kept
      sorted by insertion, so the result is the gather's whatever the order the pairs were found in.
      x_ref[:, 3] holds each atom's nearest left-out partner (squared) while building.
    - WALK_FIXED: the contact candidates between moving members and the fixed ones (fixed.pairs, `cells` the
      fixed members' static grid, never re-binned), each moving member's allowed fixed partners within the
      cutoff, ascending; its allowance becomes the smaller of the build's and the full gap to its nearest
      fixed partner left out (a fixed partner does not move: the moving atom may close all of it).

    Each row holds the allowed partners (laws.rule_verdict, then the bond and declared-pair rows searched in
    place: laws.collision_allowed written into the loop, as an inlined helper with array arguments costs the
    build 13-20 % in reference counting) within the cutoff, ascending. Returns False when the rows (the
    pairs) are too narrow: meta[META_NEED] (fixed.meta[FIXED_NEED]) tells what they need.
    """
    members, group, group_index, rule, self_gap, pair_start, pair_other = rules
    bond_start = bonds.start
    bond_other = bonds.other
    x_ref = verlet.x_ref
    nbr = verlet.nbr
    nbr_n = verlet.nbr_n
    meta = verlet.meta
    cell_start, cell_atoms, grid = cells
    n = x.shape[0]
    m = members.shape[0]
    has_pairs = pair_start[n] > 0
    if WALK == WALK_FIXED:
        fmeta = fixed.meta
        pairs = fixed.pairs
        cap = pairs.shape[1]
        fmeta[FIXED_PAIRS] = 0
        if fixed.members.shape[0] == 0 or m == 0:
            return True
        if fmeta[FIXED_BINNED] == 0:
            bin_fixed(x, fixed)
        plain = False  # the fixed atoms' margins come from allowed partners only
    else:
        meta[META_VALID] = 0
        meta[META_HALF] = 1 if upper else 0
        for i in prange(n):
            nbr_n[i] = 0
        if m == 0:
            meta[META_USED] = 0
            meta[META_VALID] = 1
            meta[META_BUILDS] += 1
            return True
        meta[META_NCELLS] = bin_members(x, members, cutoff, cell_start, cell_atoms, grid)
        plain = plain_rules(rule, self_gap, has_pairs)
    cutoff2 = cutoff * cutoff
    lo0 = grid[GRID_LO]
    lo1 = grid[GRID_LO + 1]
    lo2 = grid[GRID_LO + 2]
    cs = grid[GRID_CELL]
    d0 = np.int64(grid[GRID_DIMS])
    d1 = np.int64(grid[GRID_DIMS + 1])
    d2 = np.int64(grid[GRID_DIMS + 2])
    width = nbr.shape[1]
    xf = x.reshape(-1)  # flat views: a constant stride (see forces.pair_sums)
    rf = x_ref.reshape(-1)
    if WALK == WALK_HALF:  # each member's bound from its cell block's faces, lowered in place by later atoms
        for a in range(m):
            i = members[a]
            face = _face_bound(x[i, 0], lo0, cs, cell_coord(x[i, 0], lo0, cs, d0), d0, np.inf)
            face = _face_bound(x[i, 1], lo1, cs, cell_coord(x[i, 1], lo1, cs, d1), d1, face)
            face = _face_bound(x[i, 2], lo2, cs, cell_coord(x[i, 2], lo2, cs, d2), d2, face)
            face -= 1e-9 * cs  # cell rounding
            x_ref[i, 3] = face * face if face < np.inf else np.inf
    cnt = 0  # WALK_FIXED: the pairs so far
    for a in prange(m):
        i = np.uint32(members[a])  # unsigned: no wrap-around code for negative indices
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2]
        c0 = cell_coord(xi0, lo0, cs, d0)
        c1 = cell_coord(xi1, lo1, cs, d1)
        c2 = cell_coord(xi2, lo2, cs, d2)
        gi = group[i]
        gxi = group_index[i]
        gap_i = self_gap[gi]
        if WALK == WALK_HALF:
            near2 = x_ref[i, 3]  # i's margin so far, kept in a register through i's own candidates
        else:
            face = _face_bound(xi0, lo0, cs, c0, d0, np.inf)  # atoms outside the 3x3x3 block are farther
            face = _face_bound(xi1, lo1, cs, c1, d1, face)
            face = _face_bound(xi2, lo2, cs, c2, d2, face)
            face -= 1e-9 * cs  # cell rounding
            near2 = face * face if face < np.inf else np.inf
        own_end = cell_start[(c0 * d1 + c1) * d2 + c2 + 1]
        row = cnt
        found = 0
        # the 3x3x3 block as 9 columns along z (contiguous cells); its forward half as 5 ranges:
        # (c0, c1, c2..c2+1), (c0, c1+1, *), (c0+1, c1+q, *)
        for col in range(5 if WALK == WALK_HALF else 9):
            z_lo = max(c2 - 1, 0)
            z_hi = min(c2 + 1, d2 - 1)
            if WALK == WALK_HALF:
                if col == 0:
                    q0 = c0
                    q1 = c1
                    z_lo = c2
                else:
                    q0 = c0 if col == 1 else c0 + 1
                    q1 = c1 + 1 if col == 1 else c1 + col - 3
            else:
                q0 = c0 - 1 + col // 3
                q1 = c1 - 1 + col % 3
            if q0 < 0 or q0 >= d0 or q1 < 0 or q1 >= d1:
                continue
            base = (q0 * d1 + q1) * d2
            for p in range(cell_start[base + z_lo], cell_start[base + z_hi + 1]):
                k = np.uint32(cell_atoms[p])
                if WALK == WALK_GATHER and k == i:
                    continue
                if WALK == WALK_HALF and col == 0 and p < own_end and k <= i:
                    continue  # the own cell: each pair once
                dx = xf[3 * k] - xi0
                dy = xf[3 * k + 1] - xi1
                dz = xf[3 * k + 2] - xi2
                dd = dx * dx + dy * dy + dz * dz
                if plain:  # every candidate beyond the cutoff may set the margins: no branch (plain_rules)
                    far = dd if dd > cutoff2 else np.inf
                    near2 = min(near2, far)
                    if WALK == WALK_HALF:
                        rf[4 * k + 3] = min(rf[4 * k + 3], far)
                    if dd > cutoff2:
                        continue
                elif dd > cutoff2 and dd >= near2 and (WALK != WALK_HALF or dd >= rf[4 * k + 3]):
                    continue
                gk = group[k]
                verdict = rule_verdict(rule[gi, gk], gi == gk, abs(group_index[k] - gxi), gap_i)
                if verdict == UNLESS_BONDED:  # i's sorted bond row, searched in place
                    lo = bond_start[i]
                    hi = bond_start[i + 1]
                    while lo < hi:
                        mid = (lo + hi) // 2
                        if bond_other[mid] < k:
                            lo = mid + 1
                        elif bond_other[mid] > k:
                            hi = mid
                        else:
                            verdict = NEVER
                            break
                if verdict == NEVER and has_pairs:  # a declared pair: i's sorted pair row, searched in place
                    lo = pair_start[i]
                    hi = pair_start[i + 1]
                    while lo < hi:
                        mid = (lo + hi) // 2
                        if pair_other[mid] < k:
                            lo = mid + 1
                        elif pair_other[mid] > k:
                            hi = mid
                        else:
                            verdict = COLLIDES
                            break
                if verdict == NEVER:
                    continue
                if dd > cutoff2:  # the nearest allowed partners left out set the margins
                    if WALK == WALK_HALF:
                        near2 = min(near2, dd)
                        rf[4 * k + 3] = min(rf[4 * k + 3], dd)
                    else:
                        near2 = dd
                    continue
                if WALK == WALK_FIXED:
                    if cnt < cap:  # insert into i's sorted run of pairs
                        pairs[0, cnt] = i
                        q = cnt
                        while q > row and pairs[1, q - 1] > k:
                            pairs[1, q] = pairs[1, q - 1]
                            q -= 1
                        pairs[1, q] = k
                    cnt += 1
                elif WALK == WALK_HALF:
                    low = min(i, k)  # the pair goes into the lower atom's row only (the upper half of the rows)
                    high = max(i, k)
                    filled = nbr_n[low]
                    if filled < width:  # insert, keeping the row sorted
                        q = filled
                        while q > 0 and nbr[low, q - 1] > high:
                            nbr[low, q] = nbr[low, q - 1]
                            q -= 1
                        nbr[low, q] = high
                    nbr_n[low] = filled + 1
                else:
                    if upper and k < i:
                        continue
                    if found < width:  # insert into the sorted row
                        q = found
                        while q > 0 and nbr[i, q - 1] > k:
                            nbr[i, q] = nbr[i, q - 1]
                            q -= 1
                        nbr[i, q] = k
                    found += 1
        if WALK == WALK_FIXED:
            gap = np.sqrt(near2) - COLLISION_DISTANCE
            allowance = gap * gap * (1.0 - 1e-12) if gap < np.inf else np.inf
            x_ref[i, 3] = min(x_ref[i, 3], allowance)
        elif WALK == WALK_HALF:
            x_ref[i, 3] = near2  # later atoms that find i in their forward cells lower it in place
        else:
            nbr_n[i] = found  # > width: the build failed and the rows must grow
            # margin: how much closer than at the build any unlisted partner may come before it touches;
            # atom i may move half of it (its partner the other half). At least skin, as near2 >= cutoff^2.
            x_ref[i, 3] = margin_allowance(near2)
    if WALK == WALK_FIXED:
        fmeta[FIXED_PAIRS] = cnt
        if cnt > cap:
            fmeta[FIXED_NEED] = cnt
            meta[META_VALID] = 0
            return False
        fmeta[FIXED_NEED] = 0
        return True
    most = 0
    used = 0
    for a in range(m):
        i = members[a]
        c = nbr_n[i]
        if c > most:
            most = c
        used += c
        if WALK == WALK_HALF:
            x_ref[i, 3] = margin_allowance(x_ref[i, 3])
    return commit_list(x, x_ref, meta, used, most, width)


# numpy's error model and unsigned atom indices: cheaper builds (docs/performance.md); the serial copies see
# prange as range (numba's serial prange loops run slower)
_walk_gather = with_globals(_walk, "gather", options={"parallel": True, "error_model": "numpy"}, WALK=WALK_GATHER)
_walk_half = with_globals(_walk, "half", options={"error_model": "numpy"}, WALK=WALK_HALF, prange=range)
_walk_fixed = with_globals(_walk, "fixed", options={"error_model": "numpy"}, WALK=WALK_FIXED, prange=range)


@njit(cache=True)
def build_parallel(x, rules, bonds, cutoff, verlet, cells, upper):
    """The gather build (WALK_GATHER), in parallel: full rows, or their upper half (upper)."""
    return _walk_gather(x, rules, bonds, cutoff, verlet, cells, None, upper)


@njit(cache=True)
def build(x, rules, bonds, cutoff, verlet, cells):
    """The serial build (WALK_HALF): the upper half of the gather's rows, half the distance tests."""
    return _walk_half(x, rules, bonds, cutoff, verlet, cells, None, True)


@njit(cache=True)
def build_fixed(x, rules, bonds, cutoff, verlet, fixed):
    """The moving-fixed contact candidates (WALK_FIXED), after a build of the moving members' own list: O(moving
    atoms), fixed-fixed pairs never examined. False (the list marked invalid, fixed.meta[FIXED_NEED] the count)
    when fixed.pairs has too few columns: the caller grows it. fixed None (a scene without fixed atoms):
    nothing to do, and nothing of it compiled."""
    if fixed is None:
        return True
    return _walk_fixed(x, rules, bonds, cutoff, verlet, fixed.cells, fixed, False)




# --- small scenes: all pairs, vectorised ---------------------------------------
# Up to small_limit() members, a build tests every pair: a loop over contiguous
# arrays that numba vectorises (no grid, no branch per candidate, the rules
# looked up in a precomputed matrix). The limits are where `make bench-breakdown`
# finds the grid build level with it (docs/performance.md): later in ruled scenes,
# whose grid build tests rules for its margins. The matrix costs 8 m^2 bytes.
SMALL_MEMBERS = 384  # ruled scenes
SMALL_MEMBERS_PLAIN = 192  # scenes of plain_rules


def small_limit(plain: bool) -> int:
    """The most members a scene may have to build its list over all pairs (SMALL_MEMBERS = 0: never)."""
    return min(SMALL_MEMBERS, SMALL_MEMBERS_PLAIN) if plain else SMALL_MEMBERS


@njit(cache=True)
def allow_matrix(rules, bonds):
    """(m, m) float64: 0.0 where members a, b may collide, inf where not (and on the diagonal)."""
    members, group, group_index, rule, self_gap, pair_start, pair_other = rules
    bond_start = bonds.start
    bond_other = bonds.other
    m = members.shape[0]
    out = np.full((m, m), np.inf)
    for a in range(m):
        for b in range(a + 1, m):
            if pair_allowed(members[a], members[b], group, group_index, rule, self_gap, bond_start, bond_other,
                            pair_start, pair_other):
                out[a, b] = 0.0
                out[b, a] = 0.0
    return out


@njit(cache=True, error_model="numpy", inline="always")
def _small_row(xs, ys, zs, near, hit, allow, a, m, cut2):
    """Member a against all members: hit[b] = allowed and within the cutoff; near[b] = min(near[b], the
    squared distance of an allowed partner beyond it). Contiguous, branch-free: numba vectorises it.
    allow[a, b] (0 or inf) is added to the squared distance, so a forbidden pair is at infinity."""
    xi0 = xs[a]
    xi1 = ys[a]
    xi2 = zs[a]
    xv = xs[:m]
    yv = ys[:m]
    zv = zs[:m]
    nv = near[:m]
    hv = hit[:m]
    rv = allow[a, :m]
    for j in range(m):
        dx = xv[j] - xi0
        dy = yv[j] - xi1
        dz = zv[j] - xi2
        d = dx * dx + dy * dy + dz * dz + rv[j]
        h = d <= cut2
        hv[j] = h
        far = np.inf if h else d
        t = nv[j]
        nv[j] = far if far < t else t


@njit(cache=True, error_model="numpy")
def build_small(x, members, cutoff, small, verlet):
    """build()'s rows (sorted, allowed partners within the cutoff) by testing all member pairs.

    small (data.SmallBuild): allow: allow_matrix(); sbuf: float64 (4, m) work rows; hit: uint8, length m
    rounded up to a multiple of 8 (the padding stays 0); hidx: int64, that length + 8. Margins: each
    atom's nearest allowed partner left out, exactly (build() bounds it by its cell block's faces).
    """
    allow, sbuf, hit, hidx = small
    x_ref = verlet.x_ref
    nbr = verlet.nbr
    nbr_n = verlet.nbr_n
    meta = verlet.meta
    n = x.shape[0]
    m = members.shape[0]
    meta[META_VALID] = 0
    meta[META_HALF] = 0  # full rows
    for i in range(n):
        nbr_n[i] = 0
    xs = sbuf[0]
    ys = sbuf[1]
    zs = sbuf[2]
    near = sbuf[3]
    for a in range(m):
        i = members[a]
        xs[a] = x[i, 0]
        ys[a] = x[i, 1]
        zs[a] = x[i, 2]
        near[a] = np.inf
    cut2 = cutoff * cutoff
    width = nbr.shape[1]
    words = hit.view(np.uint64)
    most = 0
    used = 0
    for a in range(m):
        _small_row(xs, ys, zs, near, hit, allow, a, m, cut2)
        cnt = 0
        for q in range(words.shape[0]):  # 8 candidates per test; the hits of a word gathered without branches
            if words[q] != 0:
                for b in range(8 * q, 8 * q + 8):
                    hidx[cnt] = b
                    cnt += hit[b]
        i = members[a]
        nbr_n[i] = cnt
        if cnt <= width:
            for h in range(cnt):  # ascending b, members ascend: the row is sorted
                nbr[i, h] = members[hidx[h]]
        most = max(most, cnt)
        used += cnt
    for a in range(m):
        x_ref[members[a], 3] = margin_allowance(near[a])
    meta[META_NCELLS] = 0
    return commit_list(x, x_ref, meta, used, most, width)


@njit(cache=True, error_model="numpy")
def upper_pairs(verlet):
    """pairs[:, p] = (i, k) for every row entry k > i, by i then k (rows are sorted): the serial step's list.

    meta[META_GAP] = the largest k - i among them; meta[META_PAIRS] = their number: meta[META_USED], or
    half of it when full rows (symmetric) hold each pair twice. The
    loop writes every entry and advances only past upper ones (no branch to mispredict), so pairs
    needs one column to spare. False (pairs not written, the list marked invalid) when
    it has fewer than that number + 1 columns: the caller grows it.
    """
    nbr = verlet.nbr
    nbr_n = verlet.nbr_n
    pairs = verlet.pairs
    meta = verlet.meta
    count = meta[META_USED] if meta[META_HALF] else meta[META_USED] // 2
    meta[META_PAIRS] = count
    if count >= pairs.shape[1]:
        meta[META_VALID] = 0
        return False
    last = pairs.shape[1] - 1
    p = 0
    gap = 0
    for i in range(nbr_n.shape[0]):
        for q in range(nbr_n[i]):
            k = nbr[i, q]
            pairs[0, p] = i
            pairs[1, p] = k
            p = min(p + (k > i), last)  # min: never past the array, even if a row broke the symmetry
            gap = max(gap, k - i)
    meta[META_GAP] = gap
    if p != count:
        raise AssertionError("upper_pairs: the neighbour rows do not hold the pairs their build counted")
    return True


@njit(cache=True)
def first_close_pair(x, members, radius, group, group_index, rule, self_gap, bond_start, bond_other, pair_start,
                     pair_other, cell_start, cell_atoms, grid):
    """The first allowed pair (i < k, by i then k) closer than radius, or (-1, -1). Memory: the grid only."""
    m = members.shape[0]
    if m == 0:
        return -1, -1
    bin_members(x, members, radius, cell_start, cell_atoms, grid)
    lo0, lo1, lo2, cs = grid[GRID_LO], grid[GRID_LO + 1], grid[GRID_LO + 2], grid[GRID_CELL]
    d0 = np.int64(grid[GRID_DIMS])
    d1 = np.int64(grid[GRID_DIMS + 1])
    d2 = np.int64(grid[GRID_DIMS + 2])
    r2 = radius * radius
    for a in range(m):
        i = members[a]
        c0 = cell_coord(x[i, 0], lo0, cs, d0)
        c1 = cell_coord(x[i, 1], lo1, cs, d1)
        c2 = cell_coord(x[i, 2], lo2, cs, d2)
        best = -1
        for q0 in range(max(c0 - 1, 0), min(c0 + 1, d0 - 1) + 1):
            for q1 in range(max(c1 - 1, 0), min(c1 + 1, d1 - 1) + 1):
                base = (q0 * d1 + q1) * d2
                for p in range(cell_start[base + max(c2 - 1, 0)], cell_start[base + min(c2 + 1, d2 - 1) + 1]):
                    k = cell_atoms[p]
                    if k <= i or (best >= 0 and k >= best):
                        continue
                    dx = x[k, 0] - x[i, 0]
                    dy = x[k, 1] - x[i, 1]
                    dz = x[k, 2] - x[i, 2]
                    if dx * dx + dy * dy + dz * dz < r2:
                        if pair_allowed(i, k, group, group_index, rule, self_gap, bond_start, bond_other,
                                        pair_start, pair_other):
                            best = k
        if best >= 0:
            return i, best
    return -1, -1


class TooManyPairs(ValueError):
    """pairs_within found more pairs than max_pairs: .count is the count (exact), or an upper bound."""

    def __init__(self, count: int, exact: bool):
        super().__init__(count)
        self.count = count
        self.exact = exact


def estimate_pairs_within(x: np.ndarray, cutoff: float, samples: int = 256) -> float:
    """About how many pairs (i < k) are closer than cutoff: the partners of `samples` atoms spread evenly
    through the array, counted against every atom, times n / samples / 2 (numpy, no grid: milliseconds)."""
    n = x.shape[0]
    if n < 2:
        return 0.0
    pick = np.unique(np.linspace(0, n - 1, min(n, samples)).astype(np.int64))
    c2 = float(cutoff) ** 2
    partners = 0
    for i in pick:
        d = x - x[i]
        partners += int(np.count_nonzero(np.einsum("ij,ij->i", d, d) < c2)) - 1
    return partners * n / pick.shape[0] / 2.0


def pairs_within(x: np.ndarray, cutoff: float, max_pairs: int | None = None) -> np.ndarray:
    """All pairs (i < k) closer than cutoff, through the cell grid (no N^2 loop).

    With max_pairs, raises TooManyPairs when there are more, before they are listed: at once when
    estimate_pairs_within says more than 1.25 times as many (then .count is that estimate), else from the
    count of the grid build's rows (exact)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    n = x.shape[0]
    members = np.arange(n, dtype=np.int64)
    group = np.zeros(n, dtype=np.int32)
    rule = np.full((1, 1), 1, dtype=np.int8)  # RULE_ALL
    zero_csr = np.zeros(n + 1, dtype=np.int64)
    empty = np.zeros(0, dtype=np.int64)
    cell_start = np.zeros(cell_capacity(n) + 1, dtype=np.int64)
    cell_atoms = np.zeros(n, dtype=np.int32)
    grid = np.zeros(GRID_SIZE)
    rules = CollisionRules(members, group, members, rule, np.ones(1, dtype=np.int64), zero_csr, empty)
    bonds = Bonds(zero_csr, empty, np.zeros(0), np.zeros(0, dtype=np.int8))
    cells = CellGrid(cell_start, cell_atoms, grid)
    if max_pairs is not None:
        estimate = estimate_pairs_within(x, cutoff)
        if estimate > 1.25 * max_pairs:
            raise TooManyPairs(int(round(estimate)), False)
    width = 16
    while True:
        verlet = VerletList(0.0, np.zeros((n, 4)), np.zeros((n, width), dtype=np.int32), np.zeros(n, dtype=np.int32),
                            np.zeros((2, 1), dtype=np.int32), np.zeros(META_SIZE, dtype=np.int64))
        if build(x, rules, bonds, float(cutoff), verlet, cells):
            break
        width = int(verlet.meta[META_NEED])
    if max_pairs is not None:
        count = int(verlet.nbr_n.sum())
        if count > max_pairs:
            raise TooManyPairs(count, True)
    return rows_to_pairs(verlet.nbr, verlet.nbr_n)


@njit(cache=True)
def rows_to_pairs(nbr, nbr_n):
    """The list's rows as (P, 2) int64 pairs i < k, sorted by (i, k)."""
    n = nbr_n.shape[0]
    p = 0
    for i in range(n):
        for q in range(nbr_n[i]):
            if nbr[i, q] > i:
                p += 1
    out = np.empty((p, 2), dtype=np.int64)
    p = 0
    for i in range(n):
        for q in range(nbr_n[i]):
            k = nbr[i, q]
            if k > i:
                out[p, 0] = i
                out[p, 1] = k
                p += 1
    return out
