"""Integrators: the table (integrators.METHODS) and each method's runs, bit for bit across runs, threads
and kernels.
"""
from __future__ import annotations

import numba
import numpy as np
import pytest

from atom_previz.engine import World
from engine_cases import SCENES, run_world, two_strings


@pytest.mark.parametrize("integrator", ["symplectic_euler", "euler", "velocity_verlet", "rk4"])
def test_bit_identical_across_runs_threads_and_kernels(integrator, build):
    model = two_strings(5)
    ref = run_world(model, False, 1, integrator=integrator)
    runs = [run_world(model, False, 1, integrator=integrator),
            run_world(model, True, 1, integrator=integrator)]
    if numba.config.NUMBA_NUM_THREADS >= 2:
        runs.append(run_world(model, True, 2, integrator=integrator))
        runs.append(run_world(model, True, 2, integrator=integrator))
    for x, v in runs:
        assert np.array_equal(x, ref[0]) and np.array_equal(v, ref[1])


def test_the_table_is_what_the_model_and_the_cli_offer():
    """One table: the model's integrators, the scene's and the CLI's choices are its names, in its order."""
    from atom_previz.engine import INTEGRATORS, integrators
    from atom_previz.engine.data import Work
    from atom_previz.engine.world import RUN_STEPS

    assert INTEGRATORS == tuple(integrators.METHODS) == integrators.NAMES
    for name, m in integrators.METHODS.items():
        assert m.name == name and m.evaluations >= 1 and m.order >= 1 and set(m.work) <= set(Work._fields)
        assert name in RUN_STEPS  # every entry gets its own compiled loop
    assert {m.name: m.order for m in integrators.METHODS.values()} == {
        "euler": 1, "symplectic_euler": 1, "velocity_verlet": 2, "rk4": 4}
    assert {m.name: m.evaluations for m in integrators.METHODS.values()} == {
        "euler": 1, "symplectic_euler": 1, "velocity_verlet": 1, "rk4": 4}


@pytest.mark.parametrize("name", ["euler", "symplectic_euler"])
@pytest.mark.parametrize("make", SCENES, ids=["cloud-nonlinear", "cloud-linear", "cloud-pairs", "strings"])
def test_the_in_place_loop_steps_as_its_reference_kernel(make, name):
    """World steps euler and symplectic_euler with its fused in-place loop; the integrator's own kernel,
    through the generic loop (World(fused=False)), gives the same bits (the table's `loop` is a faster road)."""
    from atom_previz.engine import integrators
    from atom_previz.engine.world import RUN_STEPS

    model = make()
    w = World(model, integrator=name)
    w.parallel = False
    w.step(40)
    ref = World(model, integrator=name, fused=False)  # the integrator's own kernel, through the generic loop
    ref.parallel = False
    ref.step(40)
    assert RUN_STEPS[name].signatures  # the kernel's loop ran (World steps these with it only when not fused)
    assert integrators.METHODS[name].loop == (integrators.LOOP_FUSED_EULER if name == "euler"
                                              else integrators.LOOP_FUSED_SYMPLECTIC)
    assert np.array_equal(w.state.x, ref.state.x) and np.array_equal(w.state.v, ref.state.v)
