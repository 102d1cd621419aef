"""The paper's laws, each written once: what every kernel, the energy code and the benches call.

Impulses per tick tau on atom i from its partner k, d = c_k - c_i, d2 = |d|^2:

    damping    fd(i, m)    = -m v_i                                  (Eq. 2)
    bond       fb(i, r, k) = d (1 - r^2 / d2)    nonlinear           (Eq. 3)
                           = d (1 - r / |d|)     linear (for comparison)
    contact    fc(i, k)    = d min{0, 1 - 4 / d2} = min{0, fb(i, 2, k)}  (Eq. 4)
    plane      fc(i, i')   with i' = c_i - 2 s n, i's mirror image in a plane (unit normal n)
                           at signed distance s = (c_i - p) . n: d = -2 s n, d2 = 4 s^2

A pair collides only when the scene's collision rules allow it
(collision_allowed) and only while closer than COLLISION_DISTANCE; the
neighbour lists hold every allowed pair within list_cutoff(skin).

The helpers are inline numba functions: a kernel that calls them compiles to
the same code as the law written out in its loop. Changing a law here changes
every kernel and the energies (potentials below) together; test/reference.py
keeps an independent plain-numpy copy of each law on purpose, as the check.
"""
from __future__ import annotations

import numpy as np
from numba import njit

COLLISION_DISTANCE = 2.0  # sum of the radii of two unit balls
COLLISION_DISTANCE2 = COLLISION_DISTANCE * COLLISION_DISTANCE

LAW_NONLINEAR = 0  # Model.bond_law codes (scene `bond_law`)
LAW_LINEAR = 1

RULE_NONE = 0  # Model.rule[g, h] codes: never collide (unless listed in explicit pairs)
RULE_ALL = 1  # every pair collides
RULE_EXCEPT_BONDED = 2  # every pair that is not joined by a bond collides


@njit(cache=True, inline="always")
def damping_impulse(m, v):
    """Eq. 2: fd = -m v, one velocity component (m the atom's damping)."""
    return -(m * v)


@njit(cache=True, error_model="numpy")
def bond_coefficient(d2, r, law):
    """Eq. 3 coefficient: fb(i, r, k) = d * this. 1 - r^2/d2 (nonlinear, no square root) or 1 - r/|d| (linear)."""
    if law == LAW_NONLINEAR:
        return 1.0 - r * r / d2
    return 1.0 - r / np.sqrt(d2)


@njit(cache=True, error_model="numpy", inline="always")
def contact_coefficient(d2):
    """Eq. 4 coefficient: fc(i, k) = d * this = min{0, 1 - 4/d2}.

    No branch (about half the listed partners touch: a branch would mispredict); a partner not
    touching adds an exact zero."""
    return min(1.0 - COLLISION_DISTANCE2 / d2, 0.0)


@njit(cache=True, error_model="numpy", inline="always")
def plane_impulse(s):
    """Eq. 4 from a plane, along its normal: the contact impulse of the atom's mirror image (a fixed atom at
    distance 2 s), d * contact_coefficient(d2) with d = -2 s n. Nonzero for 0 < s < 1.

    Behind the plane (s <= 0) an exact zero: a plane is one-sided, it pushes only the atoms in front
    of it (docs/scenes.md)."""
    return -2.0 * s * contact_coefficient(4.0 * s * s) if s > 0.0 else 0.0


@njit(cache=True, inline="always")
def in_contact(d2):
    """True when two atoms at squared distance d2 touch (Eq. 4 acts)."""
    return d2 < COLLISION_DISTANCE2


@njit(cache=True, inline="always")
def list_cutoff(skin):
    """The distance within which the Verlet list holds a pair: the collision distance plus the skin."""
    return COLLISION_DISTANCE + skin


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


# rule_verdict's answers: what the groups' rule says of a pair before the bond and declared-pair rows
NEVER, COLLIDES, UNLESS_BONDED = 0, 1, 2


@njit(cache=True, inline="always")
def rule_verdict(r, same_group, gap, gap_i):
    """The groups' collision rule for a pair, from scalars: NEVER, COLLIDES, or UNLESS_BONDED.

    r is rule[g_i, g_k]; within one group (same_group) only pairs whose indices are gap >= gap_i apart (the
    group's self gap). Scalars only: the list builds call it per candidate, where array arguments of an
    inlined helper cost reference counting in the loop (docs/performance.md)."""
    if r == RULE_NONE or (same_group and gap < gap_i):
        return NEVER
    return UNLESS_BONDED if r == RULE_EXCEPT_BONDED else COLLIDES


@njit(cache=True, inline="always")
def collision_allowed(verdict, i, k, bond_start, bond_other, pair_start, pair_other, has_pairs):
    """The scene's collision rules for atoms i != k (symmetric in i, k), given rule_verdict's verdict for the
    pair: its groups' rule lets it collide (for except-bonded rules, when no bond joins it), or the scene
    declares the pair. The hot list builds search the two sorted rows in place, in this order."""
    if verdict == COLLIDES or (verdict == UNLESS_BONDED and not csr_contains(bond_start, bond_other, i, k)):
        return True
    return has_pairs and csr_contains(pair_start, pair_other, i, k)


# --- potentials (numpy, over arrays of distances s): their gradients give the impulses above ----------
def bond_potential(s, r, law):
    """U of Eq. 3 per bond, times tau: nonlinear (s^2 - r^2)/2 - r^2 ln(s/r), linear (s - r)^2 / 2."""
    return np.where(law == LAW_LINEAR, 0.5 * (s - r) ** 2, _nonlinear_potential(s, r))


def contact_potential(s):
    """U of Eq. 4 per pair, times tau: the nonlinear bond potential of rest length 2 while s < 2, else 0."""
    s = np.asarray(s, dtype=np.float64)
    u = _nonlinear_potential(s, np.full_like(s, COLLISION_DISTANCE))
    return np.where(s < COLLISION_DISTANCE, u, 0.0)


def plane_potential(s):
    """U of a plane per atom at signed distance s, times tau: half the contact potential at the mirror image's
    distance 2 s (the image mirrors the atom's motion, so the pair's distance changes twice as fast);
    0 behind the plane (s <= 0), as plane_impulse."""
    s = np.asarray(s, dtype=np.float64)
    front = s > 0
    return np.where(front, 0.5 * contact_potential(np.where(front, 2.0 * s, COLLISION_DISTANCE)), 0.0)


def _nonlinear_potential(s, r):
    safe_r = np.where(r > 0, r, 1.0)
    return 0.5 * (s * s - r * r) - np.where(r > 0, r * r * np.log(s / safe_r), 0.0)
