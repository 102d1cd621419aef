"""World: a Model, its State and Control, and the compiled step loop.

    world = World(load_scene("paper_4_6_nonrigid_strings"))
    world.control.set_atoms(world.model.actuator("tip").atoms, [0, 0, 1])
    world.step(100)          # raises SimulationError on a blow-up, state kept
    world.state.x, world.state.v, world.state.time

The whole loop over steps runs in numba: no per-atom or per-step Python code.
"""
from __future__ import annotations

import numpy as np
import numba
from numba import njit

from . import forces, integrators, neighbors
from .data import (BondPairs, Bonds, CellGrid, CollisionRules, FixedAtoms, Kick, ParallelBlocks, Planes, SmallBuild,
                   System, VerletList, Work)
from .forces import count_contacts, count_fixed_contacts
from .jit import with_globals
from .laws import list_cutoff
from .model import Model, csr_rows
from .motors import Motors
from .neighbors import (FIXED_BINNED, FIXED_NEED, FIXED_PAIRS, FIXED_SIZE, META_BUILDS, META_EVALS,
                        META_NEED, META_PAIRS, META_SIZE, META_VALID)
from .state import Control, State

STATUS_OK = 0
STATUS_GROW = 1  # neighbour list needs more capacity; the step was not taken
STATUS_FAULT = 2  # non-finite value or runaway velocity; the step was not taken

# fault array layout (int64): what the run loops report of a blow-up
FAULT_DONE = 0  # steps taken before it
FAULT_ATOMS = 1  # fault[FAULT_ATOMS:FAULT_ATOMS + 3]: up to three of the atoms that failed the check
FAULT_COUNT = 4  # how many atoms failed it
FAULT_SIZE = 5


class SimulationError(RuntimeError):
    """A run stopped because the state became non-finite or ran away."""

    def __init__(self, message: str, step: int, atoms: list[int]):
        super().__init__(message)
        self.step = step
        self.atoms = atoms


@njit(cache=True)
def _bad_atoms(x1, v1, vmax2, fault, n):
    """Record up to three of the first n atoms (the moving ones) whose new state is non-finite or faster than
    max_speed."""
    nbad = 0
    for i in range(n):
        s = v1[i, 0] * v1[i, 0] + v1[i, 1] * v1[i, 1] + v1[i, 2] * v1[i, 2]
        ok = s <= vmax2  # False for NaN too
        for d in range(3):
            if not np.isfinite(x1[i, d]):
                ok = False
        if not ok:
            if nbad < 3:
                fault[FAULT_ATOMS + nbad] = i
            nbad += 1
    fault[FAULT_COUNT] = nbad
    return nbad


def _run_steps(n_steps, x, v, xb, vb, system, ws, damping, gravity, ext, tau, dt, max_speed, fault):
    """Take up to n_steps steps of the integrator kernel `take_step` in place on (x, v), using (xb, vb) as the
    second buffer.

    The generic loop, compiled once per integrator (RUN_STEPS). Returns (steps_taken, status). On
    GROW or FAULT the state is the last good one.
    """
    vmax2 = max_speed * max_speed
    xa = x
    va = v
    xo = xb
    vo = vb
    done = 0
    status = STATUS_OK
    while done < n_steps:
        if not take_step(xa, va, xo, vo, system, ws, damping, gravity, ext, tau, dt):  # noqa: F821 (with_globals)
            status = STATUS_GROW
            break
        if _bad_atoms(xo, vo, vmax2, fault, forces.n_moving(system.fixed, xo.shape[0])) > 0:
            fault[FAULT_DONE] = done
            status = STATUS_FAULT
            break
        tmpx = xa
        xa = xo
        xo = tmpx
        tmpv = va
        va = vo
        vo = tmpv
        done += 1
    if done % 2 == 1:
        x[:, :] = xa
        v[:, :] = va
    if status == STATUS_FAULT:
        ws.cached[0] = 0
    return done, status


QBOUND_STEP = 1.21  # the thresholds of the in-place loop's speed bound: qlo = qhi / 1.21 (speeds 10 % apart)


# --- the in-place loop for euler and symplectic_euler -------------------------
# Per step: the impulse sums, each pair once (serially step_pairs; in parallel
# block_step, over blocks of atoms), then the kick into the second state buffer, counted against
# the speed check; a margin pass only when the displacement bound says an atom
# may have left its margin (a list rebuild if one did). The buffers swap only
# when every atom checked out, so a blow-up keeps the last good state. Same
# arithmetic, term for term, as integrators.euler / integrators.symplectic_euler.
def _run_inplace(n_steps, euler, x, v, xb, vb, system, blocks, damping, gravity, ext, tau, dt, max_speed, fault):
    """Take up to n_steps euler (euler=True) or symplectic_euler steps on (x, v), (xb, vb) the second buffer.

    blocks is system.blocks, an argument so that numba picks the serial or the parallel step when it compiles
    the loop, with no dispatch call per step (measurable on small scenes: docs/performance.md).
    Returns (steps_taken, status) like run_steps; (x, v) hold the result.
    """
    meta = system.verlet.meta
    x_ref = system.verlet.x_ref
    members = system.rules.members
    bonds = system.bond_pairs
    fixed = system.fixed
    planes = system.planes
    nm = forces.n_moving(fixed, x.shape[0])  # the atoms that move (the fixed ones, numbered last, are never integrated)
    s = dt / tau
    vmax2 = max_speed * max_speed
    if neighbors.needs_rebuild(x, x_ref, members, meta):  # the state may have been set directly
        meta[META_VALID] = 0
    done = 0
    status = STATUS_OK
    if not _state_sane(x, v, vmax2, fault):  # what the per-step speed check relies on
        status = STATUS_FAULT
        n_steps = 0
    xa = x
    va = v
    xo = xb
    vo = vb
    # the loop checks margins only when a bound says an atom may have left its margin: d bounds
    # every atom's displacement since the build (dt times a bound on the largest speed, summed over the
    # steps, plus the rounding of the position updates), hmin is the smallest margin
    push = not _all_plus_zero(ext)  # no controller pushes: the kick does not read ext
    builds = -1
    d = np.inf
    hmin = 0.0
    qprev = np.inf
    qhi = np.inf
    xabs = 0.0
    while done < n_steps:
        if meta[META_VALID] == 0:
            if not forces.ensure_list(xa, system):
                status = STATUS_GROW
                break
        if meta[META_BUILDS] != builds:  # a new list, or the first step of this call
            builds = meta[META_BUILDS]
            d, hmin, qprev, xabs = neighbors.reach(xa, va, x_ref, members, nm)
            hmin *= 1.0 - 1e-9
            qhi = qprev * QBOUND_STEP
        # the step reports how many new squared speeds exceed qhi and qlo: the smallest of qlo, qhi and
        # the exact maximum (a pass of its own, when some exceed qhi) bounds them
        qlo = qhi / QBOUND_STEP
        kick = Kick(va, damping, gravity, ext, s, dt, vmax2, xo, euler, push, qhi, qlo)
        if blocks is None:
            nbad, nhi, nlo = forces.step_pairs(xa, bonds, system.verlet.pairs, meta[META_PAIRS], vo, kick, fixed,
                                               planes)
        else:  # the same step in parallel over blocks of atoms
            nbad, nhi, nlo = forces.block_step_parallel(xa, bonds, system.verlet.pairs, meta[META_PAIRS],
                                                        meta[neighbors.META_GAP], blocks.bounds, vo, kick, fixed,
                                                        planes)
        if nlo == 0:
            qmax = qlo
            qhi = qlo  # speeds fell: a tighter bound next step
        elif nhi == 0:
            qmax = qhi
        else:
            qmax = forces.max_speed2(vo, nm)
            qhi = qmax * QBOUND_STEP
        # this step moved an atom by at most dt * sqrt(qmax): the old speeds for euler, the new ones for
        # symplectic_euler
        eps = 4e-16 * (xabs + d) + 1e-300  # the rounding of x + dt v, per coordinate, bounded
        d += dt * np.sqrt(qprev if euler else qmax) * (1.0 + 1e-15) + 2.0 * eps
        moved = 0
        if d > hmin:  # an atom may have left its margin: the check, as a pass
            moved = neighbors.beyond(xo, x_ref, nm)
        qprev = qmax
        if nbad > 0:
            _record_fault(euler, xa, va, vo, dt, vmax2, fault, done)
            status = STATUS_FAULT
            break
        meta[META_EVALS] += 1
        if moved > 0:
            meta[META_VALID] = 0
        tmp = xa
        xa = xo
        xo = tmp
        tmp = va
        va = vo
        vo = tmp
        done += 1
    if done % 2 == 1:
        x[:, :] = xa
        v[:, :] = va
    return done, status


@njit(cache=True)
def _all_plus_zero(a):
    """True when every entry of the (n, 3) array a is +0.0 (bit for bit)."""
    for i in range(a.shape[0]):
        for c in range(3):
            if a[i, c] != 0.0 or np.signbit(a[i, c]):
                return False
    return True


@njit(cache=True)
def _state_sane(x, v, vmax2, fault):
    """Entry check of the in-place loop: positions finite and below 1e300, speeds <= max_speed.

    Otherwise names up to three atoms in fault (as at step 0) and returns False.
    """
    nbad = 0
    for i in range(x.shape[0]):
        sp = v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2]
        ok = sp <= vmax2 and abs(x[i, 0]) < 1e300 and abs(x[i, 1]) < 1e300 and abs(x[i, 2]) < 1e300
        if not ok:
            if nbad < 3:
                fault[FAULT_ATOMS + nbad] = i
            nbad += 1
    fault[FAULT_COUNT] = nbad
    fault[FAULT_DONE] = 0
    return nbad == 0


@njit(cache=True)
def _record_fault(euler, x, v, J, dt, vmax2, fault, done):
    """Name up to three atoms whose would-be new state (new velocity in J) is bad."""
    nbad = 0
    for i in range(x.shape[0]):
        n0 = J[i, 0]
        n1 = J[i, 1]
        n2 = J[i, 2]
        if euler:
            y0 = x[i, 0] + dt * v[i, 0]
            y1 = x[i, 1] + dt * v[i, 1]
            y2 = x[i, 2] + dt * v[i, 2]
        else:
            y0 = x[i, 0] + dt * n0
            y1 = x[i, 1] + dt * n1
            y2 = x[i, 2] + dt * n2
        t = n0 * n0 + n1 * n1 + n2 * n2 + ((y0 - y0) + (y1 - y1) + (y2 - y2))
        if not t <= vmax2:
            if nbad < 3:
                fault[FAULT_ATOMS + nbad] = i
            nbad += 1
    fault[FAULT_COUNT] = nbad
    fault[FAULT_DONE] = done


run_inplace = njit(cache=True, nogil=True)(_run_inplace)  # compiled per System type: only the kernels it needs
# the generic loop, one compiled copy per integrator kernel (a new entry in integrators.METHODS gets its own)
RUN_STEPS = {m.name: with_globals(_run_steps, m.name, take_step=m.kernel) for m in integrators.METHODS.values()}


# Scenes with at least this many atoms step in parallel when numba has more than one thread: below it a
# prange region's launch and the threads' wake-up cost more than they share out (measured in
# docs/performance.md). Results are bit-identical either way.
PARALLEL_MIN_ATOMS = 10000


def uses_parallel(n_atoms: int) -> bool:
    """The kernels a World of n_atoms picks by default: parallel from PARALLEL_MIN_ATOMS, with > 1 thread."""
    return n_atoms >= PARALLEL_MIN_ATOMS and numba.get_num_threads() > 1


# Scenes of at least this many atoms whose own order scatters spatial neighbours in
# memory are stepped internally in cell order (see locality_order): scattered reads cost about twice
# as much per atom-step (docs/performance.md).
REORDER_MIN_ATOMS = 16384
REORDER_SCATTER = 0.5  # reorder when more than this fraction of consecutive atoms are not in adjacent cells


def atom_order(model: Model, reorder: bool | None = None) -> np.ndarray | None:
    """The kernels' atom order (kernel atom j is scene atom perm[j]), or None for the scene's own: the moving
    atoms first, then the fixed ones (so every per-atom pass of a step runs over the moving atoms only), each
    in locality_order's order (or the scene's)."""
    perm = locality_order(model, reorder)
    if not model.fixed.any():
        return perm
    n = model.n_atoms
    base = np.arange(n) if perm is None else perm
    f = model.fixed[base]
    perm = np.concatenate([base[~f], base[f]])
    return None if np.array_equal(perm, np.arange(n)) else perm


def locality_order(model: Model, force: bool | None = None) -> np.ndarray | None:
    """The atoms in cell order (cells of side 2 + skin, row-major, scene order within a cell), or None.

    None (keep the scene's order) when the scene is small or already local: when
    most consecutive atoms (i, i + 1) lie in the same or adjacent cells, as in
    every generated block, string and chain. force=True / False overrides.
    """
    n = model.n_atoms
    if force is False or n < 2 or (force is None and n < REORDER_MIN_ATOMS):
        return None
    x = model.x0
    cs = list_cutoff(float(model.skin))
    c = np.floor((x - x.min(axis=0)) / cs).astype(np.int64)
    if force is None:
        far = np.abs(np.diff(c, axis=0)).max(axis=1) > 1
        if far.mean() <= REORDER_SCATTER:
            return None
    perm = np.lexsort((c[:, 2], c[:, 1], c[:, 0]))  # stable; no composite key that could overflow
    if np.array_equal(perm, np.arange(n)):
        return None
    return perm


@njit(cache=True)
def _take_rows(inv, x, v, f, xs, vs, fs):
    """xs[inv[i]] = x[i] (and v, f): the public state in the kernels' order.

    Reads run in order and writes scatter (cheaper than scattered reads)."""
    for i in range(inv.shape[0]):
        j = inv[i]
        for d in range(3):
            xs[j, d] = x[i, d]
            vs[j, d] = v[i, d]
            fs[j, d] = f[i, d]


@njit(cache=True)
def _put_rows(perm, xs, vs, x, v):
    """x[perm[j]] = xs[j] (and v): the kernels' state back in scene order."""
    for j in range(perm.shape[0]):
        i = perm[j]
        for d in range(3):
            x[i, d] = xs[j, d]
            v[i, d] = vs[j, d]


def _permuted(model: Model, perm: np.ndarray, inv: np.ndarray) -> Model:
    """The model with its atoms renumbered: internal atom j is scene atom perm[j] (inv[perm[j]] = j)."""
    fields = dict(x0=model.x0[perm], v0=model.v0[perm], damping=model.damping[perm], group=model.group[perm],
                  group_index=model.group_index[perm], bonds=inv[model.bonds], pairs=inv[model.pairs],
                  fixed=model.fixed[perm])
    for a in fields.values():
        a.setflags(write=False)
    return model.replace(components=(), actuators=(), **fields)


class World:
    """One running scene: model + state + control + the compiled step.

    `parallel`: None (default) picks serial or parallel kernels by atom count and
    numba's thread count; True or False forces one. Results do not depend on it.

    `reorder`: None (default) steps a big scene whose atom order is not spatially
    local in cell order internally (locality_order); True / False forces it.
    Fixed atoms (Model.fixed) are numbered after the moving ones internally
    (atom_order) and never integrated: they keep their positions bit for bit
    and zero velocity; the planes (Model.plane_*) push every moving atom.
    Everything public stays in scene order: state, control, impulses, pairs,
    errors. A reordered scene sums each atom's forces in another order, so its
    results differ from the scene-order ones by rounding (1e-12), and are still
    bit-identical across runs and thread counts.
    `fused`: False steps euler and symplectic_euler through their kernels' generic loop instead of the
    fused in-place loop (the same bits: for checking one against the other).
    """

    def __init__(self, model: Model, integrator: str | None = None, dt: float | None = None,
                 reorder: bool | None = None, fused: bool = True):
        if integrator is not None or dt is not None:
            model = model.replace(**{k: val for k, val in (("integrator", integrator), ("dt", dt)) if val is not None})
        self.model = model
        self.parallel = None
        self.fused = fused  # False: euler and symplectic_euler step through their kernels' loop too (the same bits)
        self._perm = atom_order(model, reorder)  # kernel atom j is scene atom perm[j]
        if self._perm is not None:
            self._inv = np.empty_like(self._perm)
            self._inv[self._perm] = np.arange(self._perm.shape[0])
            model = _permuted(model, self._perm, self._inv)  # what the kernels see from here on
        self._m = model
        n = model.n_atoms
        nm = self._moving = n - int(model.fixed.sum())  # atoms 0 <= i < nm move; the fixed ones follow
        b = model.bonds
        live = ~(model.fixed[b[:, 0]] & model.fixed[b[:, 1]])  # a fixed-fixed bond has no effect: dropped
        b = b[live]
        b_rest = model.bond_rest[live]
        b_law = model.bond_law[live]
        rows = np.concatenate([b[:, 0], b[:, 1]]).astype(np.int64)
        cols = np.concatenate([b[:, 1], b[:, 0]]).astype(np.int64)
        rest = np.concatenate([b_rest, b_rest]).astype(np.float64)
        law = np.concatenate([b_law, b_law]).astype(np.int8)
        self._bond_start, self._bond_other, self._bond_rest, self._bond_law = csr_rows(n, rows, cols, rest, law)
        up = (rows < cols) & (cols < nm)  # each bond once, as (i, k) with i < k, sorted (the serial step's Newton half)
        bup_start, self._bup_other, self._bup_rest, self._bup_law = csr_rows(n, rows[up], cols[up], rest[up], law[up])
        self._bup_i = np.repeat(np.arange(n, dtype=np.int64), np.diff(bup_start))
        self._bond_gap = int((self._bup_other - self._bup_i).max()) if self._bup_i.size else 0
        up = (rows < cols) & (cols >= nm)  # the bonds from a moving atom to a fixed one, once, sorted
        a_start, a_other, a_rest, a_law = csr_rows(n, rows[up], cols[up], rest[up], law[up])
        self._anchors = BondPairs(np.repeat(np.arange(n, dtype=np.int64), np.diff(a_start)), a_other, a_rest, a_law, 0)
        del up, bup_start, a_start, b, b_rest, b_law
        del rows, cols, rest, law
        p = model.pairs
        self._pair_start, self._pair_other = csr_rows(
            n, np.concatenate([p[:, 0], p[:, 1]]).astype(np.int64), np.concatenate([p[:, 1], p[:, 0]]).astype(np.int64))
        moving = ~model.fixed
        self._members = np.flatnonzero(model.collidable & moving).astype(np.int32)  # int32: 4 B per atom less at 10^6
        fmembers = np.flatnonzero(model.collidable & model.fixed).astype(np.int32)  # the static grid's atoms
        m = self._members.shape[0]
        self._x_ref = np.zeros((n, 4))  # build positions, then each atom's allowed squared displacement
        self._x_ref[:, 3] = np.where(model.collidable & moving, 0.0, np.inf)  # never beyond it outside every rule
        # small scenes build their lists over all pairs (neighbors.build_small)
        self._rules = CollisionRules(self._members, model.group, model.group_index, model.rule, model.self_gap,
                                     self._pair_start, self._pair_other)
        self._bonds = Bonds(self._bond_start, self._bond_other, self._bond_rest, self._bond_law)
        self._bond_pairs = BondPairs(self._bup_i, self._bup_other, self._bup_rest, self._bup_law, self._bond_gap)
        plain = neighbors.plain_rules(model.rule, model.self_gap, self._pair_start[-1] > 0)
        small = 0 < m <= neighbors.small_limit(plain)
        # rows: 4 wide to start with the grid build, whose rows hold only their upper half (half the partners):
        # 16 B/atom less at 10^6 atoms; 8 with the all-pairs build (full rows). Rows grow when a build needs it.
        width = 8 if small else 4
        self._nbr = np.zeros((n, width if m else 0), dtype=np.int32)
        self._nbr_n = np.zeros(n, dtype=np.int32)
        self._pairs = np.zeros((2, 1), dtype=np.int32)  # the serial step's pairs (+ upper_pairs' spare column)
        self._meta = np.zeros(META_SIZE, dtype=np.int64)
        self._cell_start = np.zeros(neighbors.cell_capacity(m) + 1, dtype=np.int32)
        self._cell_atoms = np.zeros(m, dtype=np.int32)
        self._grid = np.zeros(neighbors.GRID_SIZE)
        self._grid[neighbors.GRID_CUTOFF] = list_cutoff(float(model.skin))
        self._grid[neighbors.GRID_AUTO] = 1.0 if model.skin_auto else 0.0
        m8 = 8 * ((m + 7) // 8) if small else 0
        self._allow = neighbors.allow_matrix(self._rules, self._bonds) if small else np.zeros((0, 0))
        self._sbuf = np.zeros((4, m if small else 0))
        self._hit = np.zeros(m8, dtype=np.uint8)
        self._hidx = np.zeros(m8 + 8 if small else 0, dtype=np.int64)
        method = integrators.METHODS[model.integrator]
        need = () if method.fused and fused else method.work  # the in-place loop needs none of them
        self._ws = Work(*(np.zeros((n if w in need else 0, 3)) for w in Work._fields if w != "cached"),
                        cached=np.zeros(1, dtype=np.int64))
        self._xb = np.zeros((n, 3))  # the second state buffer (a blow-up keeps the last good state)
        self._vb = np.zeros((n, 3))
        self._fault = np.zeros(FAULT_SIZE, dtype=np.int64)
        # the fixed members' grid, binned once, of cells no smaller than any cutoff a build may use
        fcut = max(float(model.skin), neighbors.AUTO_SKIN_MAX) if model.skin_auto else float(model.skin)
        fgrid = np.zeros(neighbors.GRID_SIZE)
        fgrid[neighbors.GRID_CUTOFF] = list_cutoff(fcut)
        fm = fmembers.shape[0]
        self._fcells = CellGrid(np.zeros((neighbors.cell_capacity(fm) if fm else 0) + 1, dtype=np.int32),
                                np.zeros(fm, dtype=np.int32), fgrid)
        self._fmembers = fmembers
        self._fpairs = np.zeros((2, 64 if fm else 0), dtype=np.int32)
        self._fmeta = np.zeros(FIXED_SIZE, dtype=np.int64)
        self._planes = Planes(np.ascontiguousarray(model.plane_point, dtype=np.float64),
                              np.ascontiguousarray(model.plane_normal, dtype=np.float64))
        self._gravity = np.ascontiguousarray(model.gravity, dtype=np.float64)
        self._damping = np.ascontiguousarray(model.damping, dtype=np.float64)
        self.control = Control(n)
        if self.model.force0 is not None:  # a saved run's held command
            self.control.force[:] = self.model.force0
        # the robots' joint motors (engine/motors.py), stepped with the world
        self.motors = Motors(self.model) if self.model.joints else None
        self._motor_force = np.zeros((n, 3)) if self.motors is not None else None
        self.state = State(self.model.x0.copy(), self.model.v0.copy(),
                           efforts=None if self.motors is None else self.motors.state.effort)
        self.set_state(self.model.x0, self.model.v0, self.model.start_time, self.model.start_step)
        if self._perm is None:  # the kernels work on the public arrays themselves
            self._x = self._v = self._f = None
        else:  # the kernels' copies, in cell order (copied in and out around each step)
            self._x = np.zeros((n, 3))
            self._v = np.zeros((n, 3))
            self._f = np.zeros((n, 3))
        self._system = None
        self._pack(False)

    @property
    def reordered(self) -> bool:
        """True when the kernels step the atoms in cell order (locality_order)."""
        return self._perm is not None

    def _kernel_state(self, force: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, v, force) in the kernels' atom order, copied in from the public state and `force` (scene order)."""
        if self._perm is None:
            return self.state.x, self.state.v, force
        _take_rows(self._inv, self.state.x, self.state.v, force, self._x, self._v, self._f)
        return self._x, self._v, self._f

    def _publish_state(self) -> None:
        """Copy the kernels' state back into the public one (scene order)."""
        if self._perm is not None:
            _put_rows(self._perm, self._x, self._v, self.state.x, self.state.v)

    def _scene_atoms(self, atoms) -> list[int]:
        return [int(a) if self._perm is None else int(self._perm[a]) for a in atoms]

    def _pack(self, parallel: bool) -> None:
        """The kernels' named data (data.System), from this world's arrays: the one place it is built. What the
        scene lacks is None (see forces._pair_impulses): the grid build has no SmallBuild, a serial step no
        ParallelBlocks, a scene without fixed atoms and planes neither FixedAtoms nor Planes."""
        m = self._m
        nm = self._moving
        blocks = max(1, min(numba.get_num_threads(), nm)) if parallel else 1
        bounds = (np.arange(blocks + 1, dtype=np.int64) * nm) // blocks  # the parallel step's blocks of moving atoms
        terms = nm < m.n_atoms or self._planes.point.shape[0] > 0  # the fixed and plane terms, or none
        self._parallel = bool(parallel)
        self._system = System(
            bonds=self._bonds, bond_pairs=self._bond_pairs, rules=self._rules,
            verlet=VerletList(float(m.skin), self._x_ref, self._nbr, self._nbr_n, self._pairs, self._meta),
            cells=CellGrid(self._cell_start, self._cell_atoms, self._grid),
            small=SmallBuild(self._allow, self._sbuf, self._hit, self._hidx) if self._allow.shape[0] > 0 else None,
            blocks=ParallelBlocks(bounds) if parallel else None,
            fixed=FixedAtoms(nm, self._anchors, self._fmembers, self._fcells, self._fpairs, self._fmeta)
            if terms else None,
            planes=self._planes if terms else None)

    def _use_parallel(self) -> bool:
        if self.parallel is not None:
            return bool(self.parallel)
        return uses_parallel(self._moving)  # the fixed atoms cost nothing per step

    def _grow_list(self) -> None:
        """Widen the neighbour rows, or lengthen the serial step's pairs or the moving-fixed pairs, to what the
        failed build needed."""
        fneed = int(self._fmeta[FIXED_NEED])
        if fneed > 0:  # the moving-fixed pairs: longer, then a new build
            self._fpairs = None
            self._fpairs = np.zeros((2, fneed + fneed // 16 + 64), dtype=np.int32)
            self._fmeta[FIXED_NEED] = 0
            self._meta[META_VALID] = 0
            self._ws.cached[0] = 0
            self._pack(self._parallel)
            return
        pairs = int(self._meta[META_PAIRS])
        if pairs >= self._pairs.shape[1]:  # the rows were built: list their pairs again, no new build
            self._pairs = None
            self._pairs = np.zeros((2, pairs + pairs // 16 + 64), dtype=np.int32)  # slack: 10^6 atoms < 300 B each
            self._pack(self._parallel)
            if neighbors.upper_pairs(self._system.verlet):
                self._meta[META_VALID] = 1
            return
        need = int(self._meta[META_NEED])
        width = max(need + max(4, need // 4), self._nbr.shape[1] + 1)
        par = self._parallel
        self._nbr = self._system = None  # free the old rows first (peak memory of big scenes)
        self._nbr = np.zeros((self._m.n_atoms, width), dtype=np.int32)
        self._meta[META_VALID] = 0
        self._ws.cached[0] = 0
        self._pack(par)

    # --- state -------------------------------------------------------------
    @property
    def integrator(self) -> str:
        return self.model.integrator

    @property
    def dt(self) -> float:
        return self.model.dt

    def reset(self) -> None:
        """Back to the scene's initial state, at its start time and step (control forces are kept; joint
        motors go back to the scene's hold)."""
        if self.motors is not None:
            self.motors.reset()  # before set_state, which gives them the start time
        self.set_state(self.model.x0, self.model.v0, self.model.start_time, self.model.start_step)

    def set_state(self, x, v, time: float = 0.0, step: int = 0) -> None:
        """The state (x, v) at `time` after `step` steps; later times are time + (steps since) * dt."""
        self.state.x[:] = x
        self.state.v[:] = v
        self.state.time = float(time)
        self.state.step = int(step)
        # time = step * dt + offset: exactly step * dt when the state is at step * dt (0 + x == x)
        self._time_offset = float(time) - int(step) * self.model.dt
        self._meta[META_VALID] = 0
        self._ws.cached[0] = 0
        self._fmeta[FIXED_BINNED] = 0  # the fixed atoms may have been moved: bin them again
        self.state.v[self.model.fixed] = 0.0
        if self.motors is not None:
            self.motors.time = float(time)
        if self.model.skin_auto:  # a new state: the next build starts from the scene's skin again
            self._meta[neighbors.META_BUILT_AT] = self._meta[META_EVALS]
            self._grid[neighbors.GRID_CUTOFF] = list_cutoff(float(self.model.skin))

    # --- stepping ----------------------------------------------------------
    def step(self, n: int = 1) -> State:
        """Advance n steps of dt. Raises SimulationError (state = last good) on a blow-up. With joint motors
        running (self.motors), one step at a time: their forces are set from each state, added to control's."""
        motors = self.motors
        if motors is None or not motors.active:
            return self._advance(int(n), self.control.force)
        f = self._motor_force
        for _ in range(int(n)):
            np.copyto(f, self.control.force)
            motors.forces(self.state.x, self.state.v, self.state.time, self.model.dt, f)
            self._advance(1, f)
        return self.state

    def _advance(self, n: int, force: np.ndarray) -> State:
        """Advance n steps of dt under the external forces `force` (scene order)."""
        method = integrators.METHODS[self.model.integrator]
        run_steps = RUN_STEPS[method.name]
        par = self._use_parallel()
        if par != self._parallel:
            self._pack(par)
        st = self.state
        x, v, force = self._kernel_state(force)
        nm = self._moving
        if nm < x.shape[0]:  # the fixed atoms' rows of every buffer: their positions, zero velocity (never written)
            v[nm:] = 0.0
            self._xb[nm:] = x[nm:]
            self._vb[nm:] = 0.0
            if self._ws.xs.shape[0]:
                self._ws.xs[nm:] = x[nm:]
        left = int(n)
        while left > 0:
            if method.fused and self.fused:
                done, status = run_inplace(left, method.loop == integrators.LOOP_FUSED_EULER, x, v, self._xb, self._vb,
                                           self._system, self._system.blocks, self._damping, self._gravity, force,
                                           self.model.tau, self.model.dt, self.model.max_speed, self._fault)
            else:
                done, status = run_steps(left, x, v, self._xb, self._vb, self._system, self._ws,
                                         self._damping, self._gravity, force, self.model.tau,
                                         self.model.dt, self.model.max_speed, self._fault)
            st.step += done
            st.time = st.step * self.model.dt + self._time_offset
            left -= done
            if status == STATUS_GROW:
                self._grow_list()
            elif status == STATUS_FAULT:
                self._publish_state()
                nbad = int(self._fault[FAULT_COUNT])
                atoms = self._scene_atoms(self._fault[FAULT_ATOMS:FAULT_ATOMS + min(3, nbad)])
                raise SimulationError(
                    f"simulation blew up at step {st.step + 1} (t={(st.step + 1) * self.model.dt:.6g}): "
                    f"{nbad} atom(s) non-finite or faster than max_speed={self.model.max_speed:g}, "
                    f"e.g. atom(s) {', '.join(map(str, atoms))}; try a smaller dt or check overlaps",
                    st.step + 1, atoms)
        self._publish_state()
        return st

    # --- quantities ----------------------------------------------------------
    @property
    def force_evaluations(self) -> int:
        return int(self._meta[META_EVALS])

    @property
    def neighbor_builds(self) -> int:
        return int(self._meta[META_BUILDS])

    def neighbor_pairs(self) -> np.ndarray:
        """The current Verlet list as (P, 2) pairs i < k in scene order, sorted (rebuilt if stale)."""
        self.ensure_neighbors()
        pairs = neighbors.rows_to_pairs(self._nbr, self._nbr_n)
        nf = int(self._fmeta[FIXED_PAIRS])
        if nf:  # the moving-fixed pairs (i < k: fixed atoms are numbered last)
            pairs = np.concatenate([pairs, self._fpairs[:, :nf].T.astype(np.int64)])
            if self._perm is None:
                return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
        if self._perm is None:
            return pairs
        pairs = np.sort(self._perm[pairs], axis=1)
        return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))] if pairs.size else pairs

    # --- inspection: what tests and tools read (the kernels own these arrays: read, never write) -------------
    @property
    def system(self) -> System:
        """The kernels' named data as they stand (data.System; atoms in the kernels' order): the Verlet list
        (system.verlet: build positions and allowances x_ref, rows nbr/nbr_n, pairs, meta), the grid
        (system.cells), the collision rules (system.rules), the fixed atoms (system.fixed)."""
        return self._system

    @property
    def damping(self) -> np.ndarray:
        """Per-atom damping m in the kernels' order (the kick's Eq. 2 factor)."""
        return self._damping

    def ensure_neighbors(self) -> np.ndarray:
        """Keep the list valid for the current state; returns the positions in the kernels' order."""
        x = self._kernel_state(self.control.force)[0]
        while not forces.ensure_list(x, self._system):
            self._grow_list()
        return x

    def impulses(self, x: np.ndarray | None = None) -> np.ndarray:
        """Total impulse per tick from bonds and collisions (Eq. 3 + 4) at x (default: the state)."""
        x = self.state.x if x is None else np.ascontiguousarray(x, dtype=np.float64)
        if self._perm is not None:
            x = np.ascontiguousarray(x[self._perm])
        out = np.zeros_like(x)
        while not forces.evaluate(x, self._system, out):
            self._grow_list()
        self._ws.cached[0] = 0
        if self._perm is not None:
            scene = np.empty_like(out)
            scene[self._perm] = out
            return scene
        return out

    def contacts(self) -> int:
        """Colliding pairs now (|c_k - c_i| < 2 among allowed pairs)."""
        x = self.ensure_neighbors()
        return int(count_contacts(x, self._nbr, self._nbr_n)) + int(
            count_fixed_contacts(x, self._fpairs, self._fmeta[FIXED_PAIRS]))

    def kinetic_energy(self) -> float:
        v = self.state.v
        return 0.5 * float(np.einsum("ij,ij->", v, v))

    def momentum(self) -> np.ndarray:
        return self.state.v.sum(axis=0)

    def potential_energy(self) -> float:
        """Bond, contact and gravitational potential (quantities.py; external forces have none)."""
        from .quantities import potential_energy

        return potential_energy(self.model, self.state.x, self.neighbor_pairs())

    def energy(self) -> float:
        """Kinetic + bond + contact + gravitational potential energy (quantities.py)."""
        return self.kinetic_energy() + self.potential_energy()

    def energy_terms(self) -> dict:
        """{"kinetic", "bond", "contact", "gravity", "plane": value}: the terms of energy()."""
        from .quantities import energy_terms

        return energy_terms(self.model, self.state.x, self.state.v, self.neighbor_pairs())
