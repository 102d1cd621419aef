"""The study's scenes: the paper's Section 4 examples, a stiff case, a rope on a fixed rod and a floor
plane (planes and fixed atoms), and derived probes.

Each entry says how far down the dt sweep goes (k_min: dt = tau * 2**k), so
that cheap two-atom scenes are swept far below the paper's dt and the 140-atom
strings stay affordable. `smooth` marks scenes without contact (the force is
smooth, so the integrators' classical orders apply).
"""
from __future__ import annotations

import math

# omega of a single nonlinear bond at its rest length (see small_bond_scene)
TAU = 0.01


def small_bond_scene(amplitude: float = 0.01, rest: float = 2.0, tau: float = TAU, steps: int = 1000) -> dict:
    """Two atoms bonded at rest length `rest`, stretched by a fraction `amplitude`: the linear regime.

    Eq. 3's coefficient (s^2 - r^2)/s has slope 2 at s = r, the impulse is per tick
    tau, so each atom feels an acceleration 2 (s - r) / tau and the separation obeys
    s'' = -4 (s - r) / tau: omega = 2 / sqrt(tau) (reduced mass 1/2 for the pair).
    Symplectic Euler / velocity Verlet are stable for omega dt < 2, i.e. dt < sqrt(tau).
    """
    h = 0.5 * rest * (1.0 + amplitude)
    return {"name": "bond_small_amplitude",
            "description": f"one nonlinear bond (rest {rest:g}) stretched {amplitude:.0%}: linear regime",
            "tau": tau, "steps": steps,
            "atoms": {"positions": [[0.0, -h, 0.0], [0.0, h, 0.0]]},
            "bonds": [[0, 1, rest]]}


def bond_omega(tau: float = TAU) -> float:
    """Angular frequency of a nonlinear bond's small oscillation: 2 / sqrt(tau)."""
    return 2.0 / tau ** 0.5


def linear_slip_speed(rest: float, tau: float = TAU) -> float:
    """Continuous-time threshold for a linear bond: relative KE u^2/4 > barrier r^2 / (2 tau)."""
    return rest * math.sqrt(2.0 / tau)


def approach_scene(u: float, rest: float | None, law: str = "nonlinear", tau: float = TAU,
                   gap: float | None = None) -> dict:
    """Two atoms approaching head-on along y at relative speed u.

    rest given: a bond at rest length `rest`, atoms start at that distance (map 5,
    Section 3.2 / Figure 1: does the bond stop them slipping through each other?).
    rest None: no bond, a collision pair starting `gap` apart (map 6, tunnelling).
    """
    if rest is not None:
        h = 0.5 * rest
        return {"name": f"approach_bond_{law}", "tau": tau, "bond_law": law,
                "atoms": {"positions": [[0.0, -h, 0.0], [0.0, h, 0.0]],
                          "velocities": [[0.0, 0.5 * u, 0.0], [0.0, -0.5 * u, 0.0]]},
                "bonds": [[0, 1, rest]], "max_speed": 1.0e4}
    g = 4.0 if gap is None else gap
    return {"name": "approach_collision", "tau": tau,
            "atoms": {"positions": [[0.0, -0.5 * g, 0.0], [0.0, 0.5 * g, 0.0]],
                      "velocities": [[0.0, u, 0.0], [0.0, 0.0, 0.0]]},
            "collisions": [[0, 1]], "max_speed": 1.0e4}


def drape_scene(tau: float = TAU, steps: int = 300) -> dict:
    """A small rope_over_pole on a floor: a 10-atom rope (each atom bonded to its next 3) falls across a
    fixed rod of 5 overlapping atoms and its ends come down onto a floor plane: planes and fixed atoms."""
    return {"name": "drape_on_floor",
            "description": "a 10-atom rope falls across a fixed 5-atom rod onto a floor plane (planes, fixed atoms)",
            "tau": tau, "steps": steps, "gravity": [0.0, 0.0, -9.81],
            "planes": [{"name": "floor", "point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0]}],
            "components": [
                {"name": "rod", "string": {"count": 5, "start": [0.0, -2.0, 2.5], "step": [0.0, 1.0, 0.0]},
                 "fixed": True},
                {"name": "rope", "string": {"count": 10, "start": [-4.5, 0.0, 5.0], "step": [1.0, 0.0, 0.0]},
                 "bonds": {"nearest": 3}, "damping": 0.02}],
            "collide": "all"}


# name -> scene spec, smooth, k_min for the full study, k_min for --quick, optional watch
# pairs and optional steps (trajectory horizon, default the scene's own `steps`)
STUDY_SCENES = {
    "bond": dict(scene="paper_4_1_bond", smooth=True, k_min=-10, quick=-7),
    "bond_damped": dict(scene="paper_4_1_bond_damped", smooth=True, k_min=-10, quick=-7),
    "bond_small_amplitude": dict(scene=small_bond_scene(), smooth=True, k_min=-10, quick=-7),
    "string_2bonds": dict(scene="paper_4_2_string_2bonds", smooth=True, k_min=-6, quick=-4),
    "headon_rest": dict(scene="paper_4_3_headon_rest", smooth=False, k_min=-8, quick=-5, watch=[[0, 1]]),
    "nonaligned_rest": dict(scene="paper_4_4_nonaligned_rest", smooth=False, k_min=-8, quick=-5),
    "nonaligned_behind": dict(scene="paper_4_4_nonaligned_behind", smooth=False, k_min=-8, quick=-5),
    "nonaligned_against": dict(scene="paper_4_4_nonaligned_against", smooth=False, k_min=-8, quick=-5),
    "strings_rigid": dict(scene="paper_4_5_strings_rigid", smooth=False, k_min=-6, quick=-4),
    "short_to_long": dict(scene="paper_4_5_short_to_long", smooth=False, k_min=-6, quick=-4),
    "long_to_short": dict(scene="paper_4_5_long_to_short", smooth=False, k_min=-6, quick=-4),
    # chaotic: rk4 at dt and dt/2 part by 1e-2 at t = 8 and by ~6 at t = 40, so trajectory
    # errors use the first 8 s (first collision and entanglement); stability uses all 40 s
    "nonrigid_strings": dict(scene="paper_4_6_nonrigid_strings", smooth=False, k_min=-5, quick=-3, steps=800),
    "stiff_packing": dict(scene="stiff_packing", smooth=False, k_min=-7, quick=-4),
    # planes and fixed atoms: a rope draped over a fixed rod, its ends on a floor plane
    "drape_on_floor": dict(scene=drape_scene(), smooth=False, k_min=-6, quick=-4),
}
QUICK_SCENES = ("bond", "bond_damped", "bond_small_amplitude", "headon_rest", "stiff_packing")
K_MAX = 5  # dt up to 32 tau: well past every method's failure
