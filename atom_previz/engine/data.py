"""The kernels' data, by name: numba-compatible named tuples of arrays, packed by World._pack.

Atom indices are the kernels' (World may step a big scene in cell order; see
world.locality_order). Arrays marked "written" are the kernels' working state:
they change in place during a run; everything else is the scene's, read-only.
"""
from __future__ import annotations

from collections import namedtuple

Bonds = namedtuple("Bonds", "start other rest law")
Bonds.__doc__ = """Every bond from both ends, as CSR rows sorted by partner: atom i's bonds are e in
start[i] <= e < start[i + 1], partner other[e], rest length rest[e] and law law[e] (laws.LAW_*).
What the gather (forces.impulses) and the collision rules (RULE_EXCEPT_BONDED) read."""

BondPairs = namedtuple("BondPairs", "i k rest law gap")
BondPairs.__doc__ = """Every bond once, as (i[e], k[e]) with i < k, sorted by (i, k); rest, law as in Bonds;
gap = the largest k - i (0 without bonds). What the pair steps (forces.pair_sums, step_pairs,
block_step) read: each bond computed once, the opposite impulse handed to the partner."""

CollisionRules = namedtuple("CollisionRules", "members group group_index rule self_gap pair_start pair_other")
CollisionRules.__doc__ = """Who may collide with whom (laws.collision_allowed): members (int32, ascending) are the
atoms in some rule or declared pair, the only ones the lists hold; group, group_index, rule and
self_gap as in Model; the declared pairs as CSR rows (pair_start, pair_other) sorted by partner."""

VerletList = namedtuple("VerletList", "skin x_ref nbr nbr_n pairs meta")
VerletList.__doc__ = """The neighbour list (all written). skin: the scene's. x_ref (n, 4): each atom's position at
the last build and the squared displacement it may make before the list can miss a contact.
nbr[i, :nbr_n[i]]: atom i's listed partners, ascending (full rows, or their upper half k > i:
meta[META_HALF]). pairs (2, capacity): the rows' upper half as (i, k) pairs, i < k, sorted
(meta[META_PAIRS] of them, neighbors.upper_pairs). meta: the bookkeeping (neighbors.META_*)."""

CellGrid = namedtuple("CellGrid", "cell_start cell_atoms grid")
CellGrid.__doc__ = """The grid the builds bin members into (all written): cell_start (CSR over cells), cell_atoms
(members in cell order), grid (neighbors.GRID_*: geometry of the last binning, the cutoff the next
build lists pairs within, and whether `skin: auto` moves it)."""

SmallBuild = namedtuple("SmallBuild", "allow sbuf hit hidx")
SmallBuild.__doc__ = """The all-pairs build of a small scene (neighbors.build_small): allow (m, m), 0.0 where two
members may collide, inf where not; its work arrays sbuf, hit, hidx (written). System.small is None
for a scene that uses the grid build."""

ParallelBlocks = namedtuple("ParallelBlocks", "bounds")
ParallelBlocks.__doc__ = """How a parallel step is shared out (System.blocks is None serially): bounds, T + 1
ascending atom indices, the T blocks of moving atoms of forces.block_step_parallel (bounds[-1] = the
number of moving atoms)."""

FixedAtoms = namedtuple("FixedAtoms", "moving bonds members cells pairs meta")
FixedAtoms.__doc__ = """The atoms that never move (`fixed: true`), in the kernels' order after the moving ones:
atoms 0 <= i < moving move, the others are fixed (never integrated, velocity 0, not in
CollisionRules.members). bonds: BondPairs of the bonds from a moving atom i to a fixed atom k
(i < k; fixed-fixed bonds are dropped). members: the fixed atoms in some collision rule (int32,
ascending); cells: their CellGrid, binned once (neighbors.bin_fixed), cells of side >= the largest
cutoff. pairs (2, capacity, written): the contact candidates (i moving, k fixed), sorted by (i, k),
meta[FIXED_PAIRS] of them (neighbors.build_fixed); meta: neighbors.FIXED_* (written)."""

Planes = namedtuple("Planes", "point normal")
Planes.__doc__ = """The scene's planes: point (P, 3) a point of each, normal (P, 3) its unit normal, towards
the side the atoms live on (laws.plane_impulse). (0, 3) without planes."""

System = namedtuple("System", "bonds bond_pairs rules verlet cells small blocks fixed planes")
System.__doc__ = """What a force evaluation needs: Bonds, BondPairs, CollisionRules, VerletList, CellGrid,
SmallBuild, ParallelBlocks, FixedAtoms and Planes. forces.evaluate(x, system, out) keeps the list
valid and sums the impulses. What a scene does not use is None, so numba compiles only its path
(forces._pair_impulses): small for the grid build, blocks when serial, fixed and planes (both) without
fixed atoms and planes."""

Work = namedtuple("Work", "j j_cached xs vs kx kv cached")
Work.__doc__ = """The integrators' own state (written): the (n, 3) work arrays, (0, 3) for those an integrator does
not use (integrators.METHODS[name].work names the ones it uses). j: impulses; j_cached: impulses kept
from the end of the previous step; xs, vs, kx, kv: Runge-Kutta stage point and accumulated slopes;
cached (int64[1]): 1 while j_cached holds the impulses at the current positions (velocity_verlet)."""

Kick = namedtuple("Kick", "v damping gravity ext s dt vmax2 x_out euler push qhi qlo")
Kick.__doc__ = """What the kick of euler / symplectic_euler takes besides the impulse sums (forces.kick_range,
step_pairs, block_step): the velocities v, per-atom damping, gravity (3,), ext (n, 3) the external forces, s = dt / tau,
dt, vmax2 the squared speed limit, x_out the new positions (written), euler (the old velocity drifts the
positions) or symplectic_euler, push (False: ext is all +0.0 and not read), and the two thresholds
qhi, qlo the new squared speeds are counted against (world.run_inplace's bound on the largest speed)."""
