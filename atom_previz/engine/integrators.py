"""Integrators: one small numba function each, one shared signature, and the table of them (METHODS).

    step(x, v, x1, v1, system, ws, damping, gravity, ext, tau, dt) -> bool

reads the state (x, v), writes the next one into (x1, v1), and returns False
only when the neighbour list needs more room (the step is then retried).
The scene's ODE is  c' = v,  v' = a  with
    a_i = (J_i(c) - m_i v_i) / tau + gravity + ext_i
where J is the paper's impulse per tick from bonds and collisions (Eq. 3, 4),
m the damping of Eq. 2 and tau the paper's tick. With s = dt / tau the
impulse-scaled updates below reduce exactly to the paper's when dt == tau.

system is data.System (what forces.evaluate needs); ws is data.Work, the (N, 3)
work arrays: World allocates only those its integrator's entry in METHODS
names (the others are (0, 3)). Damping is laws.damping_impulse (Eq. 2).
Only the moving atoms, 0 <= i < system.fixed.moving, are integrated: the fixed
ones (numbered last) are never written, and World keeps their rows of every
state buffer at their positions and zero velocity.

World steps each integrator through world.RUN_STEPS[name] (one compiled loop
per kernel), except those whose `loop` in METHODS is fused: euler and
symplectic_euler are stepped by world.run_inplace, a fused loop with the same
arithmetic term for term (each pair once, then the kick); their functions here
are the reference forms (tested bit for bit against it). Both loops write into
a second state buffer and swap, so a blow-up keeps the last good state.
Adding an integrator: its step function here, one entry in METHODS.
"""
from __future__ import annotations

from dataclasses import dataclass

from numba import njit

from . import forces
from .laws import damping_impulse


@njit(cache=True)
def euler(x, v, x1, v1, system, ws, damping, gravity, ext, tau, dt):
    """Eq. 1 as printed: c(n+1) = c(n) + tau v(n), v(n+1) = v(n) + j(n)."""
    j = ws.j
    if not forces.evaluate(x, system, j):
        return False
    s = dt / tau
    for i in range(forces.n_moving(system.fixed, x.shape[0])):
        m = damping[i]
        for d in range(3):
            x1[i, d] = x[i, d] + dt * v[i, d]
            v1[i, d] = v[i, d] + s * (j[i, d] + damping_impulse(m, v[i, d])) + dt * (gravity[d] + ext[i, d])
    ws.cached[0] = 0
    return True


@njit(cache=True)
def symplectic_euler(x, v, x1, v1, system, ws, damping, gravity, ext, tau, dt):
    """Appendix A's Atom::move(): v += j, then c += tick * v (the new velocity)."""
    j = ws.j
    if not forces.evaluate(x, system, j):
        return False
    s = dt / tau
    for i in range(forces.n_moving(system.fixed, x.shape[0])):
        m = damping[i]
        for d in range(3):
            vn = v[i, d] + s * (j[i, d] + damping_impulse(m, v[i, d])) + dt * (gravity[d] + ext[i, d])
            v1[i, d] = vn
            x1[i, d] = x[i, d] + dt * vn
    ws.cached[0] = 0
    return True


@njit(cache=True)
def velocity_verlet(x, v, x1, v1, system, ws, damping, gravity, ext, tau, dt):
    """Velocity Verlet (kick-drift-kick); damping -m v/tau treated implicitly in the last
    half kick, so the scheme stays second order and exactly symplectic when m = 0.
    Reuses the impulses of the previous step's end (one evaluation per step)."""
    jc = ws.j_cached
    cached = ws.cached
    if cached[0] == 0:
        if not forces.evaluate(x, system, jc):
            return False
        cached[0] = 1
    h = 0.5 * dt / tau
    hd = 0.5 * dt
    n = forces.n_moving(system.fixed, x.shape[0])
    for i in range(n):
        m = damping[i]
        for d in range(3):
            vh = v[i, d] + h * (jc[i, d] + damping_impulse(m, v[i, d])) + hd * (gravity[d] + ext[i, d])
            v1[i, d] = vh
            x1[i, d] = x[i, d] + dt * vh
    cached[0] = 0
    if not forces.evaluate(x1, system, jc):
        return False
    for i in range(n):
        den = 1.0 + h * damping[i]  # the second half kick's damping (Eq. 2), solved for the new velocity
        for d in range(3):
            v1[i, d] = (v1[i, d] + h * jc[i, d] + hd * (gravity[d] + ext[i, d])) / den
    cached[0] = 1
    return True


@njit(cache=True)
def _rk4_stage(x, v, xs, vs, kx, kv, j, damping, gravity, ext, tau, w, c, first, n):
    """k = f(xs, vs); accumulate w * k into (kx, kv); then next stage point x + c * k (atoms i < n)."""
    inv = 1.0 / tau
    for i in range(n):
        m = damping[i]
        for d in range(3):
            ax = vs[i, d]
            av = (j[i, d] + damping_impulse(m, vs[i, d])) * inv + gravity[d] + ext[i, d]
            if first:
                kx[i, d] = w * ax
                kv[i, d] = w * av
            else:
                kx[i, d] += w * ax
                kv[i, d] += w * av
            xs[i, d] = x[i, d] + c * ax
            vs[i, d] = v[i, d] + c * av


@njit(cache=True)
def rk4(x, v, x1, v1, system, ws, damping, gravity, ext, tau, dt):
    """Classical fourth-order Runge-Kutta on (c, v): four force evaluations per step."""
    j = ws.j
    xs = ws.xs
    vs = ws.vs
    kx = ws.kx
    kv = ws.kv
    n = forces.n_moving(system.fixed, x.shape[0])
    xf = x.reshape(-1)
    vf = v.reshape(-1)
    xsf = xs.reshape(-1)
    vsf = vs.reshape(-1)
    for e in range(3 * n):  # the moving rows: the fixed atoms' rows of xs hold their positions (World)
        xsf[e] = xf[e]
        vsf[e] = vf[e]
    # stage 1 at (x, v); stage points for 2 and 3 at half step, 4 at full step
    if not forces.evaluate(xs, system, j):
        return False
    _rk4_stage(x, v, xs, vs, kx, kv, j, damping, gravity, ext, tau, 1.0, 0.5 * dt, True, n)
    if not forces.evaluate(xs, system, j):
        return False
    _rk4_stage(x, v, xs, vs, kx, kv, j, damping, gravity, ext, tau, 2.0, 0.5 * dt, False, n)
    if not forces.evaluate(xs, system, j):
        return False
    _rk4_stage(x, v, xs, vs, kx, kv, j, damping, gravity, ext, tau, 2.0, dt, False, n)
    if not forces.evaluate(xs, system, j):
        return False
    _rk4_stage(x, v, xs, vs, kx, kv, j, damping, gravity, ext, tau, 1.0, 0.0, False, n)
    sixth = dt / 6.0
    for i in range(n):
        for d in range(3):
            x1[i, d] = x[i, d] + sixth * kx[i, d]
            v1[i, d] = v[i, d] + sixth * kv[i, d]
    ws.cached[0] = 0
    return True


# how World steps a method: its own run loop (world.RUN_STEPS), or the fused in-place loop (world.run_inplace)
# with the kick of euler or of symplectic_euler (the kernels' arithmetic, each pair once, then the kick)
LOOP_KERNEL, LOOP_FUSED_EULER, LOOP_FUSED_SYMPLECTIC = "kernel", "fused_euler", "fused_symplectic"


@dataclass(frozen=True)
class Method:
    """One integrator: what the model, the CLI, the study and the node know of it."""

    name: str  # the scene's `integrator`, the CLI's --integrator, the node's parameter
    evaluations: int  # force evaluations per step
    order: int  # classical order of accuracy
    work: tuple  # the data.Work arrays its kernel uses
    kernel: object  # its step function (signature above)
    loop: str = LOOP_KERNEL  # how World steps it (LOOP_*)

    @property
    def fused(self) -> bool:
        """World steps it with the fused in-place loop (run_inplace), not its kernel's run loop."""
        return self.loop != LOOP_KERNEL


METHODS = {m.name: m for m in (
    Method("euler", 1, 1, ("j",), euler, loop=LOOP_FUSED_EULER),
    Method("symplectic_euler", 1, 1, ("j",), symplectic_euler, loop=LOOP_FUSED_SYMPLECTIC),
    Method("velocity_verlet", 1, 2, ("j_cached",), velocity_verlet),
    Method("rk4", 4, 4, ("j", "xs", "vs", "kx", "kv"), rk4),
)}
NAMES = tuple(METHODS)  # in table order
ORDER = {m.name: m.order for m in METHODS.values()}  # views of the table, by name
EVALS_PER_STEP = {m.name: m.evaluations for m in METHODS.values()}
