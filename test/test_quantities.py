"""The energy (engine/quantities.py): each term against the work of its force, and free fall's budget."""
import numpy as np
import pytest

from reference import allowed_pairs, fb, fc

from atom_previz.engine import World, build_model
from atom_previz.engine.quantities import ENERGY_TERMS, energy_terms

TAU = 0.01


def _model(**extra):
    data = dict(tau=TAU, atoms=dict(positions=[[0.0, 0.0, 0.0], [3.0, 0.5, -0.2]]))
    data.update(extra)
    return build_model(data, "<test>")


def _work(accel, a, b, n=2001):
    """Work of the acceleration field accel(x) on atom 1 moved straight from a to b (Simpson's rule)."""
    s = np.linspace(0.0, 1.0, n)
    f = np.array([accel(a + t * (b - a)) @ (b - a) for t in s])
    return (f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum()) / (3 * (n - 1))


def _positions(x1):
    return np.array([[0.0, 0.0, 0.0], x1])


@pytest.mark.parametrize("law", ["nonlinear", "linear"])
def test_bond_term_is_minus_the_work_of_the_bond_force(law):
    m = _model(bonds=[[0, 1, 2.0]], bond_law=law)
    a, b = np.array([3.5, 0.4, -0.3]), np.array([1.2, 0.9, 0.5])  # through the rest length, stretched to squeezed

    def accel(x1):  # on atom 1: -fb(0 <- 1)
        return -fb(np.zeros(3), x1, 2.0, linear=law == "linear") / TAU

    u = [energy_terms(m, _positions(x), np.zeros((2, 3)), np.zeros((0, 2), np.int64))["bond"] for x in (a, b)]
    assert u[1] - u[0] == pytest.approx(-_work(accel, a, b), rel=1e-9)
    at_rest = energy_terms(m, _positions(np.array([2.0, 0, 0])), np.zeros((2, 3)), np.zeros((0, 2)))
    assert at_rest["bond"] == pytest.approx(0.0, abs=1e-12)  # zero at rest length


def test_contact_term_is_minus_the_work_of_the_collision_force():
    m = _model(collisions="all")
    pairs = np.array(allowed_pairs(m), dtype=np.int64)
    a, b = np.array([2.6, 0.3, 0.0]), np.array([0.9, 0.6, 0.4])  # from out of reach to deep contact

    def accel(x1):
        return -fc(np.zeros(3), x1) / TAU

    u = [energy_terms(m, _positions(x), np.zeros((2, 3)), pairs)["contact"] for x in (a, b)]
    assert u[0] == 0.0
    # the force's kink where contact starts (s = 2) costs Simpson's rule its order: more points
    assert u[1] - u[0] == pytest.approx(-_work(accel, a, b, n=40001), rel=1e-9)


def test_gravity_term_is_minus_the_work_of_gravity():
    g = np.array([0.3, -1.0, -9.81])
    m = _model(gravity=g.tolist())
    a, b = np.array([3.0, 0.5, -0.2]), np.array([-1.0, 4.0, 2.5])
    u = [energy_terms(m, _positions(x), np.zeros((2, 3)), np.zeros((0, 2)))["gravity"] for x in (a, b)]
    assert u[1] - u[0] == pytest.approx(-_work(lambda x1: g, a, b), rel=1e-12)


def test_kinetic_term_and_the_sum():
    m = _model(bonds=[[0, 1, 2.0]], gravity=[0, 0, -1])
    v = np.array([[1.0, 2.0, 3.0], [-0.5, 0.0, 0.25]])
    w = World(m)
    w.state.v[:] = v
    terms = w.energy_terms()
    assert tuple(terms) == ENERGY_TERMS
    assert terms["kinetic"] == pytest.approx(0.5 * (v * v).sum())
    assert terms["gravity"] == pytest.approx(-0.2)  # -g.x = 1 * (0 + -0.2)
    assert w.energy() == pytest.approx(sum(terms.values()), rel=1e-14)


def _free_fall(integrator, dt, steps):
    m = build_model(dict(tau=TAU, gravity=[0, 0, -2.0], atoms=dict(positions=[[0, 0, 5.0], [4, 0, 0]],
                                                                    velocities=[[1, 0, 3], [0, 0, 0]])), "<fall>")
    w = World(m, integrator=integrator, dt=dt)
    e0 = w.energy()
    w.step(steps)
    return e0, w.energy()


def test_free_fall_symplectic_euler_energy_error_is_first_order():
    # symplectic Euler under constant g: E(t) - E0 = -N |g|^2 t dt / 2 exactly (N = 2 atoms)
    T = 2.0
    errs = []
    for dt in (0.01, 0.005, 0.0025):
        e0, e1 = _free_fall("symplectic_euler", dt, int(round(T / dt)))
        errs.append(e1 - e0)
        assert e1 - e0 == pytest.approx(-2 * 4.0 * T * dt / 2, rel=1e-9)
    assert errs[0] / errs[1] == pytest.approx(2.0, rel=1e-6) and errs[1] / errs[2] == pytest.approx(2.0, rel=1e-6)


def test_free_fall_velocity_verlet_conserves_energy():
    e0, e1 = _free_fall("velocity_verlet", 0.01, 200)
    assert e0 != 0.0
    assert abs(e1 - e0) < 1e-11 * (1 + abs(e0))
