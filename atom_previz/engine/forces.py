"""The impulse kernels: the paper's laws (Eq. 2-4, in laws.py) summed over bonds and contacts, in numba.

Every kernel returns *impulses per tick tau* as the paper defines them; the
integrators turn them into accelerations (impulse / tau). The gather
(impulses, a test-only kernel) defines the order of every sum: each atom sums its own bonds, then
its own contacts, partners ascending, so the result does not depend on the
thread count, and fb(i, r, k) = -fb(k, r, i) holds bit for bit (c_i - c_k is
exactly -(c_k - c_i) in IEEE arithmetic). The steps compute each pair once and
hand the opposite impulse to the partner, in an order that reproduces the
gather's sums bit for bit: serially in flat loops (step_pairs, pair_sums), in
parallel over blocks of atoms (block_step). Both then take the same vectorised
velocity and position update (kick_range).

The laws themselves (Eq. 2-4, the collision distance) are the inline helpers of
laws.py; the kernels here only decide the order of the sums and the loops. The
kernels take the named data of data.py (Bonds, BondPairs, System, ...).
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from . import neighbors
from .laws import bond_coefficient, contact_coefficient, damping_impulse, in_contact, plane_impulse
from .jit import serial_and_parallel


@njit(cache=True, error_model="numpy")
def kick_range(x, vo, kick, lo, hi):
    """The velocity and position update of euler / symplectic_euler of atoms lo <= i < hi, from the impulse
    sums in vo; kick: data.Kick (v, damping, gravity, ext, s, dt, vmax2, x_out, euler, push, qhi, qlo).

    vo[i] becomes atom i's new velocity v + s (J - m v) + dt (gravity + ext), x_out[i] its new position
    x + dt w (w the old velocity for euler, the new one otherwise), the integrators' arithmetic term
    for term. Returns (nbad, above qhi, above qlo): how many new squared speeds fail the run's check
    (above vmax2, or NaN), and exceed qhi and qlo (the run loop's bound on the largest speed,
    world._run_inplace). Flat views, and no float maximum or margin check inside: the loops
    vectorise (docs/performance.md).

    push=False: ext is all +0.0 (no controller pushes), so dt (gravity + ext) is the same constant for
    every atom and ext is not read.
    """
    v, damping, gravity, ext, s, dt, vmax2, x_out, euler, push, qhi, qlo = kick
    xf = x.reshape(-1)
    vf = v.reshape(-1)
    of = vo.reshape(-1)
    yf = x_out.reshape(-1)
    ef = ext.reshape(-1)
    g0 = gravity[0]
    g1 = gravity[1]
    g2 = gravity[2]
    nbad = 0
    nhi = 0
    nlo = 0
    # the two loops below are one written twice: with the whole atom update in an inline helper the second
    # one no longer vectorises (checked in the assembly)
    if push:  # a loop of its own: reading ext in the loop below would keep it scalar
        for i in range(lo, hi):
            b = 3 * i
            m = damping[i]
            v0 = vf[b]
            v1 = vf[b + 1]
            v2 = vf[b + 2]
            n0 = v0 + s * (of[b] + damping_impulse(m, v0)) + dt * (g0 + ef[b])
            n1 = v1 + s * (of[b + 1] + damping_impulse(m, v1)) + dt * (g1 + ef[b + 1])
            n2 = v2 + s * (of[b + 2] + damping_impulse(m, v2)) + dt * (g2 + ef[b + 2])
            of[b] = n0
            of[b + 1] = n1
            of[b + 2] = n2
            q = n0 * n0 + n1 * n1 + n2 * n2
            nbad += 0 if q <= vmax2 else 1  # (NaN counts)
            nhi += 0 if q <= qhi else 1
            nlo += 0 if q <= qlo else 1
            # x_out is then finite too: x is (checked on entry to the run, then each step), w is, and
            # |x| < 1e300 (checked on entry) cannot overflow in fewer than ~1e300 / (dt max_speed) steps
            yf[b] = xf[b] + dt * (v0 if euler else n0)
            yf[b + 1] = xf[b + 1] + dt * (v1 if euler else n1)
            yf[b + 2] = xf[b + 2] + dt * (v2 if euler else n2)
        return nbad, nhi, nlo
    a0 = dt * (g0 + 0.0)  # the push of every atom when ext is all +0.0: the same bits as with ext read
    a1 = dt * (g1 + 0.0)
    a2 = dt * (g2 + 0.0)
    for i in range(lo, hi):
        b = 3 * i
        m = damping[i]
        v0 = vf[b]
        v1 = vf[b + 1]
        v2 = vf[b + 2]
        n0 = v0 + s * (of[b] + damping_impulse(m, v0)) + a0
        n1 = v1 + s * (of[b + 1] + damping_impulse(m, v1)) + a1
        n2 = v2 + s * (of[b + 2] + damping_impulse(m, v2)) + a2
        of[b] = n0
        of[b + 1] = n1
        of[b + 2] = n2
        q = n0 * n0 + n1 * n1 + n2 * n2
        nbad += 0 if q <= vmax2 else 1
        nhi += 0 if q <= qhi else 1
        nlo += 0 if q <= qlo else 1
        yf[b] = xf[b] + dt * (v0 if euler else n0)
        yf[b + 1] = xf[b + 1] + dt * (v1 if euler else n1)
        yf[b + 2] = xf[b + 2] + dt * (v2 if euler else n2)
    return nbad, nhi, nlo


def _impulses(x, bonds, nbr, nbr_n, out):
    """out[i] = J_i, the impulse per tick on atom i from its bonds (Eq. 3) and contacts (Eq. 4). Test-only.

    A gather: atom i sums its own bonds (CSR order, partners ascending) and
    then, into the same sum, its own Verlet-list partners (ascending; only
    pairs closer than 2 push), so the sum runs in the same order whatever the
    thread count, the skin or the moment the list was built. Written out, with no helper calls
    inside the loop (numba's per-call array bookkeeping would dominate); flat views as in pair_sums.

    It reads full rows (both directions: the all-pairs build of small scenes, or build_parallel with
    upper=False) and defines the order of every sum: the steps (step_pairs, block_step) and pair_sums give
    its bits (tested). prange over atoms in the parallel copy. bonds: data.Bonds. Scenes without fixed
    atoms or planes only (their terms are in pair_sums and block_step).
    """
    bond_start, bond_other, bond_rest, bond_law = bonds
    xf = x.reshape(-1)
    of = out.reshape(-1)
    for i in prange(x.shape[0]):
        b = 3 * i
        xi0 = xf[b]
        xi1 = xf[b + 1]
        xi2 = xf[b + 2]
        j0 = 0.0  # one sum per atom: its bonds, then its contacts (step_pairs adds in this order too)
        j1 = 0.0
        j2 = 0.0
        for e in range(bond_start[i], bond_start[i + 1]):
            k = 3 * bond_other[e]
            dx = xf[k] - xi0
            dy = xf[k + 1] - xi1
            dz = xf[k + 2] - xi2
            d2 = dx * dx + dy * dy + dz * dz
            c = bond_coefficient(d2, bond_rest[e], bond_law[e])
            j0 += c * dx
            j1 += c * dy
            j2 += c * dz
        for p in range(nbr_n[i]):
            k = 3 * nbr[i, p]
            dx = xf[k] - xi0
            dy = xf[k + 1] - xi1
            dz = xf[k + 2] - xi2
            c = contact_coefficient(dx * dx + dy * dy + dz * dz)
            j0 += c * dx
            j1 += c * dy
            j2 += c * dz
        of[b] = j0
        of[b + 1] = j1
        of[b + 2] = j2


@njit(cache=True, inline="always")
def _fixed_arrays(fixed, planes, bonds, pairs, x):
    """The arrays of fixed (data.FixedAtoms) and planes (data.Planes) a step reads, unpacked (a parallel loop
    takes arrays, not named tuples): the bonds to fixed atoms, their count, the moving-fixed pairs, their
    count, the planes' points and normals, their count. Without them (None): empty counts, stand-in arrays."""
    if fixed is None:
        fb_i, fb_k, fb_rest, fb_law, _ = bonds
        nfb = 0
        fpairs = pairs
        nfp = 0
    else:
        fb_i, fb_k, fb_rest, fb_law, _ = fixed.bonds
        nfb = fb_i.shape[0]
        fpairs = fixed.pairs
        nfp = fixed.meta[neighbors.FIXED_PAIRS]
    if planes is None:
        point = x
        normal = x
        npl = 0
    else:
        point = planes.point
        normal = planes.normal
        npl = point.shape[0]
    return fb_i, fb_k, fb_rest, fb_law, nfb, fpairs, nfp, point, normal, npl


@njit(cache=True, inline="always")
def _first_at_least(a, n, v):
    """The first index p < n with a[p] >= v (a[:n] ascending), n if none."""
    lo = 0
    hi = n
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, error_model="numpy", inline="always")
def _anchor_sums(xf, of, bond_i, bond_k, bond_rest, bond_law, e0, e1):
    """of[i] += Eq. 3 of the bonds e0 <= e < e1 from a moving atom i to a fixed atom (data.FixedAtoms.bonds):
    the fixed end takes no impulse."""
    for e in range(e0, e1):
        i = np.uint32(3 * bond_i[e])
        k = np.uint32(3 * bond_k[e])
        dx = xf[k] - xf[i]
        dy = xf[k + 1] - xf[i + 1]
        dz = xf[k + 2] - xf[i + 2]
        c = bond_coefficient(dx * dx + dy * dy + dz * dz, bond_rest[e], bond_law[e])
        of[i] += c * dx
        of[i + 1] += c * dy
        of[i + 2] += c * dz


@njit(cache=True, error_model="numpy", inline="always")
def _fixed_contact_sums(xf, of, pairs, p0, p1):
    """of[i] += Eq. 4 of the contact candidates p0 <= p < p1 (i moving, k fixed: data.FixedAtoms.pairs)."""
    for p in range(p0, p1):
        i = np.uint32(3 * pairs[0, p])
        k = np.uint32(3 * pairs[1, p])
        dx = xf[k] - xf[i]
        dy = xf[k + 1] - xf[i + 1]
        dz = xf[k + 2] - xf[i + 2]
        c = contact_coefficient(dx * dx + dy * dy + dz * dz)
        of[i] += c * dx
        of[i + 1] += c * dy
        of[i + 2] += c * dz


@njit(cache=True, error_model="numpy", inline="always")
def _plane_sums(xf, of, point, normal, lo, hi):
    """of[i] += each plane's impulse (laws.plane_impulse) on atoms lo <= i < hi, planes in order."""
    for i in range(lo, hi):
        b = 3 * i
        for q in range(point.shape[0]):
            n0 = normal[q, 0]
            n1 = normal[q, 1]
            n2 = normal[q, 2]
            j = plane_impulse((xf[b] - point[q, 0]) * n0 + (xf[b + 1] - point[q, 1]) * n1
                              + (xf[b + 2] - point[q, 2]) * n2)
            of[b] += j * n0
            of[b + 1] += j * n1
            of[b + 2] += j * n2


def _block_step(x, bonds, pairs, n_pairs, pair_gap, bounds, vo, kick, fixed=None, planes=None):
    """step_pairs' result, bit for bit, in parallel over contiguous blocks of atoms, each pair still computed
    once (but for the few between blocks). kick: data.Kick; None: vo gets the impulse sums only (pair_sums'
    result), and the counts are 0 (None is decided at compile time: that copy has no kick).

    Block t (atoms bounds[t] <= a < bounds[t + 1]) adds to its own atoms only, in
    this order: the bonds from earlier blocks (their upper side: each such bond
    computed a second time, here), its own bonds (the upper side only when the
    upper atom is its own), the contact pairs from earlier blocks likewise, its
    own pairs; then it takes its atoms' kick. An atom's partners in earlier
    blocks are all below those in its own block, and those in later blocks all
    above, so every atom still receives its terms in ascending partner order,
    bonds first: the order of step_pairs and of the gather, whatever the number
    of blocks. Pairs from earlier blocks are looked for among the lower atoms
    within bonds.gap / pair_gap (the largest k - i, META_GAP) below the block:
    a boundary layer in a scene whose atom order is spatially local.

    bonds: data.BondPairs. One block, [0, n), gives step_pairs' bits too, but serial worlds keep
    step_pairs: it is faster on one thread (docs/performance.md).

    fixed (data.FixedAtoms), planes (data.Planes): the blocks cover the moving atoms (bounds[-1] =
    fixed.moving); each block adds its atoms' bonds and contacts to fixed atoms after its own bonds and
    pairs, and its atoms' plane impulses last: step_pairs' order.
    """
    bond_i, bond_k, bond_rest, bond_law, bond_gap = bonds
    fb_i, fb_k, fb_rest, fb_law, nfb, fpairs, nfp, point, normal, npl = _fixed_arrays(fixed, planes, bonds, pairs, x)
    fpi = fpairs[0]
    xf = x.reshape(-1)
    of = vo.reshape(-1)
    nb = bond_i.shape[0]
    pi = pairs[0]
    nbad = 0
    nhi = 0
    nlo = 0
    for t in prange(bounds.shape[0] - 1):
        lo = bounds[t]
        hi = bounds[t + 1]
        for j in range(3 * lo, 3 * hi):
            of[j] = 0.0
        e0 = _first_at_least(bond_i, nb, lo - bond_gap)
        e1 = _first_at_least(bond_i, nb, lo)
        e2 = _first_at_least(bond_i, nb, hi)
        for e in range(e0, e1):  # bonds from earlier blocks: their upper atoms of this block
            k = np.uint32(bond_k[e])
            if k >= lo and k < hi:
                i = np.uint32(3 * bond_i[e])
                k3 = np.uint32(3 * k)
                dx = xf[k3] - xf[i]
                dy = xf[k3 + 1] - xf[i + 1]
                dz = xf[k3 + 2] - xf[i + 2]
                c = bond_coefficient(dx * dx + dy * dy + dz * dz, bond_rest[e], bond_law[e])
                of[k3] -= c * dx
                of[k3 + 1] -= c * dy
                of[k3 + 2] -= c * dz
        for e in range(e1, e2):  # this block's bonds
            i = np.uint32(3 * bond_i[e])
            k = np.uint32(bond_k[e])
            k3 = np.uint32(3 * k)
            dx = xf[k3] - xf[i]
            dy = xf[k3 + 1] - xf[i + 1]
            dz = xf[k3 + 2] - xf[i + 2]
            c = bond_coefficient(dx * dx + dy * dy + dz * dz, bond_rest[e], bond_law[e])
            of[i] += c * dx
            of[i + 1] += c * dy
            of[i + 2] += c * dz
            if k < hi:  # a later block's atom: its block adds this term
                of[k3] -= c * dx
                of[k3 + 1] -= c * dy
                of[k3 + 2] -= c * dz
        # this block's bonds to fixed atoms
        _anchor_sums(xf, of, fb_i, fb_k, fb_rest, fb_law, _first_at_least(fb_i, nfb, lo),
                     _first_at_least(fb_i, nfb, hi))
        p0 = _first_at_least(pi, n_pairs, lo - pair_gap)
        p1 = _first_at_least(pi, n_pairs, lo)
        p2 = _first_at_least(pi, n_pairs, hi)
        for p in range(p0, p1):  # contact pairs from earlier blocks
            k = np.uint32(pairs[1, p])
            if k >= lo and k < hi:
                i = np.uint32(3 * pairs[0, p])
                k3 = np.uint32(3 * k)
                dx = xf[k3] - xf[i]
                dy = xf[k3 + 1] - xf[i + 1]
                dz = xf[k3 + 2] - xf[i + 2]
                c = contact_coefficient(dx * dx + dy * dy + dz * dz)
                of[k3] -= c * dx
                of[k3 + 1] -= c * dy
                of[k3 + 2] -= c * dz
        for p in range(p1, p2):  # this block's pairs
            i = np.uint32(3 * pairs[0, p])
            k = np.uint32(pairs[1, p])
            k3 = np.uint32(3 * k)
            dx = xf[k3] - xf[i]
            dy = xf[k3 + 1] - xf[i + 1]
            dz = xf[k3 + 2] - xf[i + 2]
            c = contact_coefficient(dx * dx + dy * dy + dz * dz)
            of[i] += c * dx
            of[i + 1] += c * dy
            of[i + 2] += c * dz
            if k < hi:
                of[k3] -= c * dx
                of[k3 + 1] -= c * dy
                of[k3 + 2] -= c * dz
        # this block's contacts with fixed atoms, then its atoms' planes
        _fixed_contact_sums(xf, of, fpairs, _first_at_least(fpi, nfp, lo), _first_at_least(fpi, nfp, hi))
        if npl > 0:
            _plane_sums(xf, of, point, normal, lo, hi)
        if kick is not None:
            r = kick_range(x, vo, kick, lo, hi)
            nbad += r[0]
            nhi += r[1]
            nlo += r[2]
    return nbad, nhi, nlo


# numpy's error model, as in step_pairs: a division by zero (atoms that coincide mid-run) gives inf / nan, which
# the run's speed check reports as a SimulationError in both kernels alike (python's model raised ZeroDivisionError)
# Test-only kernels: the gather (impulses, impulses_parallel) is the order the steps are checked against, bit for
# bit, and no World path calls it; nor the serial block_step (Worlds step blocks in parallel only), which the tests
# run with any number of blocks.
impulses, impulses_parallel = serial_and_parallel(_impulses, error_model="numpy")
block_step, block_step_parallel = serial_and_parallel(_block_step, error_model="numpy")


@njit(cache=True, inline="always")
def _scatter(out, i, k, fx, fy, fz):
    """out[i:i+3] += f, out[k:k+3] -= f on a flat (3n) view: one pair's impulse on both atoms (inlined)."""
    out[i] += fx
    out[i + 1] += fy
    out[i + 2] += fz
    out[k] -= fx
    out[k + 1] -= fy
    out[k + 2] -= fz


@njit(cache=True, error_model="numpy")
def pair_sums(x, bonds, pairs, n_pairs, out, fixed=None, planes=None):
    """out[i] = atom i's sum of bond (Eq. 3), then contact (Eq. 4) impulses, each pair computed once: a flat
    loop over the bonds, then one over the contact pairs (see step_pairs).

    The (n, 3) arrays are read through flat views, atom i at 3 i: a constant stride (numba indexes x[i, c]
    by the array's runtime row length), which lets the zeroing and step_pairs' kick vectorise.
    bonds: data.BondPairs; pairs[:, :n_pairs]: the contact candidates (i, k), i < k, sorted.

    fixed (data.FixedAtoms), planes (data.Planes): out gets the moving atoms' sums only (the fixed atoms'
    rows are not written); each moving atom adds its bonds to fixed atoms after its other bonds, its
    contacts with fixed atoms after its other contacts (fixed atoms are numbered last: each row's
    ascending order), then the planes."""
    bond_i, bond_k, bond_rest, bond_law, _ = bonds
    fb_i, fb_k, fb_rest, fb_law, nfb, fpairs, nfp, point, normal, npl = _fixed_arrays(fixed, planes, bonds, pairs, x)
    xf = x.reshape(-1)
    of = out.reshape(-1)
    n3 = of.shape[0]
    if fixed is not None:
        n3 = 3 * fixed.moving
    for j in range(n3):
        of[j] = 0.0
    for e in range(bond_i.shape[0]):
        i = np.uint32(3 * bond_i[e])  # unsigned: no negative-index wrap-around code; numpy's error model: no
        k = np.uint32(3 * bond_k[e])  # zero-division branch (a division by zero gives inf / nan)
        dx = xf[k] - xf[i]
        dy = xf[k + 1] - xf[i + 1]
        dz = xf[k + 2] - xf[i + 2]
        c = bond_coefficient(dx * dx + dy * dy + dz * dz, bond_rest[e], bond_law[e])
        _scatter(of, i, k, c * dx, c * dy, c * dz)
    _anchor_sums(xf, of, fb_i, fb_k, fb_rest, fb_law, 0, nfb)
    for p in range(n_pairs):
        i = np.uint32(3 * pairs[0, p])
        k = np.uint32(3 * pairs[1, p])
        dx = xf[k] - xf[i]
        dy = xf[k + 1] - xf[i + 1]
        dz = xf[k + 2] - xf[i + 2]
        c = contact_coefficient(dx * dx + dy * dy + dz * dz)
        _scatter(of, i, k, c * dx, c * dy, c * dz)
    _fixed_contact_sums(xf, of, fpairs, 0, nfp)
    if npl > 0:
        _plane_sums(xf, of, point, normal, 0, n3 // 3)


@njit(cache=True, error_model="numpy")
def step_pairs(x, bonds, pairs, n_pairs, vo, kick, fixed=None, planes=None):
    """One euler / symplectic_euler step from the Verlet pairs: the gather's impulse sums (impulses), bit for
    bit, with each pair computed once (Newton's third law), then the kick (kick_range; its result returned).

    Serial only. Three flat loops, no loop per atom (whose varying trip counts
    mispredict): over the bonds (bonds.i[e] < bonds.k[e], data.BondPairs), over the
    contact candidates (pairs[0, p] < pairs[1, p], p < n_pairs: the upper half
    of the Verlet rows, neighbors.upper_pairs), then the kick. Both pair lists
    are sorted by (lower atom, upper atom), so atom a receives its terms in
    ascending partner order -- first as the upper atom of pairs whose lower
    atom is below a, then its own upper pairs -- which is exactly the gather's
    order; and each term is exactly the gather's: fb(k, r, i) = -fb(i, r, k) in
    IEEE arithmetic and a + (-b) == a - b. Each atom's one sum (in vo) takes its
    bonds first, then its contacts, as the gather's does.

    fixed, planes: as in pair_sums; the kick takes the moving atoms only (fixed.moving).
    """
    pair_sums(x, bonds, pairs, n_pairs, vo, fixed, planes)
    n = x.shape[0]
    if fixed is not None:
        n = fixed.moving
    return kick_range(x, vo, kick, 0, n)


@njit(cache=True)
def max_speed2(v, n=-1):
    """The largest squared speed in v (NaN ignored: the run's speed check counts it); of its first n rows
    (the moving atoms) when n >= 0."""
    vf = v.reshape(-1)
    q = 0.0
    for i in range(v.shape[0] if n < 0 else n):
        b = 3 * i
        s = vf[b] * vf[b] + vf[b + 1] * vf[b + 1] + vf[b + 2] * vf[b + 2]
        q = s if s > q else q
    return q


@njit(cache=True)
def count_contacts(x, nbr, nbr_n):
    """Number of colliding pairs (|c_k - c_i| < 2), each pair counted once."""
    n = x.shape[0]
    c = 0
    for i in range(n):
        for p in range(nbr_n[i]):
            k = nbr[i, p]
            if k > i:
                dx = x[k, 0] - x[i, 0]
                dy = x[k, 1] - x[i, 1]
                dz = x[k, 2] - x[i, 2]
                if in_contact(dx * dx + dy * dy + dz * dz):
                    c += 1
    return c


@njit(cache=True)
def count_fixed_contacts(x, pairs, n_pairs):
    """Number of touching pairs among the moving-fixed candidates pairs[:, :n_pairs]."""
    c = 0
    for p in range(n_pairs):
        i = pairs[0, p]
        k = pairs[1, p]
        dx = x[k, 0] - x[i, 0]
        dy = x[k, 1] - x[i, 1]
        dz = x[k, 2] - x[i, 2]
        if in_contact(dx * dx + dy * dy + dz * dz):
            c += 1
    return c


@njit(cache=True)
def n_moving(fixed, n):
    """The atoms that move, the first of the kernels' order: all n without fixed atoms (fixed None), else
    fixed.moving (data.FixedAtoms)."""
    if fixed is None:
        return n
    return fixed.moving


# The kernels a scene needs are chosen by its data's types, when numba compiles: data.System holds None
# for what the scene lacks (small: the grid build; blocks: serial; fixed, planes: neither), and each
# helper below tests its arguments against None, which numba resolves at compile time. A scene compiles
# only its own path: serial or parallel, all-pairs or grid build, with or without the fixed and plane terms
# (world.run_inplace chooses its step the same way, from its `blocks` argument).
@njit(cache=True, error_model="numpy")
def _pair_impulses(x, bonds, pairs, n_pairs, pair_gap, blocks, out, fixed, planes):
    """out = the impulse sums from the Verlet pairs: pair_sums serially (blocks None), else in parallel over
    blocks (block_step_parallel without its kick); the same bits either way."""
    if blocks is None:
        pair_sums(x, bonds, pairs, n_pairs, out, fixed, planes)
    else:
        block_step_parallel(x, bonds, pairs, n_pairs, pair_gap, blocks.bounds, out, None, fixed, planes)


@njit(cache=True)
def ensure_list(x, system):
    """Keep the Verlet list valid for x; False if it needs wider rows or more pairs (the caller grows them)."""
    verlet = system.verlet
    grid = system.cells.grid
    if neighbors.needs_rebuild(x, verlet.x_ref, system.rules.members, verlet.meta):
        if grid[neighbors.GRID_AUTO] > 0.0:
            neighbors.auto_skin(x, verlet.x_ref, system.rules.members, verlet.meta, grid)
        if not build_list(x, system):
            return False
        if not neighbors.build_fixed(x, system.rules, system.bonds, grid[neighbors.GRID_CUTOFF], verlet, system.fixed):
            return False
        if not neighbors.upper_pairs(verlet):
            return False
    return True


@njit(cache=True)
def build_list(x, system):
    """One list build: all pairs for a small scene (system.small, data.SmallBuild), else the grid build: in
    parallel (system.blocks) the gather build of the rows' upper halves, serially the build that examines
    each pair once (the same rows and margins)."""
    return _build(x, system, system.small, system.blocks)


@njit(cache=True)
def _build(x, system, small, blocks):
    cutoff = system.cells.grid[neighbors.GRID_CUTOFF]
    if small is not None:
        return neighbors.build_small(x, system.rules.members, cutoff, small, system.verlet)
    if blocks is not None:
        return neighbors.build_parallel(x, system.rules, system.bonds, cutoff, system.verlet, system.cells, True)
    return neighbors.build(x, system.rules, system.bonds, cutoff, system.verlet, system.cells)


@njit(cache=True)
def evaluate(x, system, out):
    """out = total impulse per tick on every atom from bonds and collisions (Eq. 3 + 4).

    Keeps the Verlet list valid first. Returns False if the list needs more
    capacity (the caller grows it and retries the step).
    """
    if not ensure_list(x, system):
        return False
    meta = system.verlet.meta
    _pair_impulses(x, system.bond_pairs, system.verlet.pairs, meta[neighbors.META_PAIRS], meta[neighbors.META_GAP],
                   system.blocks, out, system.fixed, system.planes)
    meta[neighbors.META_EVALS] += 1
    return True
