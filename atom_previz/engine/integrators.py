"""Integrators: one small numba function each, one shared signature.

    step(x, v, x1, v1, system, ws, damping, gravity, ext, tau, dt) -> bool

reads the state (x, v), writes the next one into (x1, v1), and returns False
only when the neighbour list needs more room (the step is then retried).
The scene's ODE is  c' = v,  v' = a  with
    a_i = (J_i(c) - m_i v_i) / tau + gravity + ext_i
where J is the paper's impulse per tick from bonds and collisions (Eq. 3, 4),
m the damping of Eq. 2 and tau the paper's tick. With s = dt / tau the
impulse-scaled updates below reduce exactly to the paper's when dt == tau.

ws is a tuple of (N, 3) work arrays: (J, J_cached, xs, vs, kx, kv); World
allocates only those its integrator uses (the others are (0, 3)).

World steps euler and symplectic_euler through its own fused in-place loop
(world.run_inplace: same arithmetic, no second state buffer); these functions
are the reference forms and serve velocity_verlet and rk4 through run_steps.
Note for numba's on-disk cache: it does not notice changes in functions that a
cached function calls from another module; after changing forces/neighbors,
delete the *.nbi / *.nbc files (make clean-cache).
"""
from __future__ import annotations

from numba import njit

from . import forces
from .neighbors import META_FCACHE

EULER = 0
SYMPLECTIC_EULER = 1
VELOCITY_VERLET = 2
RK4 = 3
CODES = {"euler": EULER, "symplectic_euler": SYMPLECTIC_EULER, "velocity_verlet": VELOCITY_VERLET, "rk4": RK4}
# force evaluations per step and the classical order of each method
EVALS_PER_STEP = {"euler": 1, "symplectic_euler": 1, "velocity_verlet": 1, "rk4": 4}
ORDER = {"euler": 1, "symplectic_euler": 1, "velocity_verlet": 2, "rk4": 4}


@njit(cache=True)
def euler(x, v, x1, v1, system, ws, damping, gravity, ext, tau, dt):
    """Eq. 1 as printed: c(n+1) = c(n) + tau v(n), v(n+1) = v(n) + j(n)."""
    j = ws[0]
    if not forces.evaluate(x, system, j):
        return False
    s = dt / tau
    for i in range(x.shape[0]):
        m = damping[i]
        for d in range(3):
            x1[i, d] = x[i, d] + dt * v[i, d]
            v1[i, d] = v[i, d] + s * (j[i, d] - m * v[i, d]) + dt * (gravity[d] + ext[i, d])
    system[16][META_FCACHE] = 0
    return True


@njit(cache=True)
def symplectic_euler(x, v, x1, v1, system, ws, damping, gravity, ext, tau, dt):
    """Appendix A's Atom::move(): v += j, then c += tick * v (the new velocity)."""
    j = ws[0]
    if not forces.evaluate(x, system, j):
        return False
    s = dt / tau
    for i in range(x.shape[0]):
        m = damping[i]
        for d in range(3):
            vn = v[i, d] + s * (j[i, d] - m * v[i, d]) + dt * (gravity[d] + ext[i, d])
            v1[i, d] = vn
            x1[i, d] = x[i, d] + dt * vn
    system[16][META_FCACHE] = 0
    return True


@njit(cache=True)
def velocity_verlet(x, v, x1, v1, system, ws, damping, gravity, ext, tau, dt):
    """Velocity Verlet (kick-drift-kick); damping -m v/tau treated implicitly in the last
    half kick, so the scheme stays second order and exactly symplectic when m = 0.
    Reuses the impulses of the previous step's end (one evaluation per step)."""
    jc = ws[1]
    meta = system[16]
    if meta[META_FCACHE] == 0:
        if not forces.evaluate(x, system, jc):
            return False
        meta[META_FCACHE] = 1
    h = 0.5 * dt / tau
    hd = 0.5 * dt
    for i in range(x.shape[0]):
        m = damping[i]
        for d in range(3):
            vh = v[i, d] + h * (jc[i, d] - m * v[i, d]) + hd * (gravity[d] + ext[i, d])
            v1[i, d] = vh
            x1[i, d] = x[i, d] + dt * vh
    meta[META_FCACHE] = 0
    if not forces.evaluate(x1, system, jc):
        return False
    for i in range(x.shape[0]):
        den = 1.0 + h * damping[i]
        for d in range(3):
            v1[i, d] = (v1[i, d] + h * jc[i, d] + hd * (gravity[d] + ext[i, d])) / den
    meta[META_FCACHE] = 1
    return True


@njit(cache=True)
def _rk4_stage(x, v, xs, vs, kx, kv, j, damping, gravity, ext, tau, w, c, first):
    """k = f(xs, vs); accumulate w * k into (kx, kv); then next stage point x + c * k."""
    inv = 1.0 / tau
    for i in range(x.shape[0]):
        m = damping[i]
        for d in range(3):
            ax = vs[i, d]
            av = (j[i, d] - m * vs[i, d]) * inv + gravity[d] + ext[i, d]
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
    j = ws[0]
    xs = ws[2]
    vs = ws[3]
    kx = ws[4]
    kv = ws[5]
    xs[:, :] = x
    vs[:, :] = v
    # stage 1 at (x, v); stage points for 2 and 3 at half step, 4 at full step
    if not forces.evaluate(xs, system, j):
        return False
    _rk4_stage(x, v, xs, vs, kx, kv, j, damping, gravity, ext, tau, 1.0, 0.5 * dt, True)
    if not forces.evaluate(xs, system, j):
        return False
    _rk4_stage(x, v, xs, vs, kx, kv, j, damping, gravity, ext, tau, 2.0, 0.5 * dt, False)
    if not forces.evaluate(xs, system, j):
        return False
    _rk4_stage(x, v, xs, vs, kx, kv, j, damping, gravity, ext, tau, 2.0, dt, False)
    if not forces.evaluate(xs, system, j):
        return False
    _rk4_stage(x, v, xs, vs, kx, kv, j, damping, gravity, ext, tau, 1.0, 0.0, False)
    sixth = dt / 6.0
    for i in range(x.shape[0]):
        for d in range(3):
            x1[i, d] = x[i, d] + sixth * kx[i, d]
            v1[i, d] = v[i, d] + sixth * kv[i, d]
    system[16][META_FCACHE] = 0
    return True
