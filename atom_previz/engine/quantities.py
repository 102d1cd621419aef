"""Conserved and monitored quantities: energies and momentum (unit-mass atoms).

The energy is E = kinetic + bond + contact + gravity + plane, the terms of ENERGY_TERMS:
  kinetic         sum |v|^2 / 2
  nonlinear bond  U(s) = ((s^2 - r^2)/2 - r^2 ln(s/r)) / tau   (Eq. 3)
  linear bond     U(s) = (s - r)^2 / (2 tau)
  contact         U(s) = ((s^2 - 4)/2 - 4 ln(s/2)) / tau for s < 2, else 0   (Eq. 4)
  gravity         -g . x per atom
  plane           U(2s) / 2 at distance s in front of it (laws.plane_potential)
Each potential's gradient is minus its acceleration (J / tau, or g), so E is conserved
by the exact motion without damping or external forces. The potentials are laws.bond_potential,
laws.contact_potential and laws.plane_potential, next to the laws whose work they are.
Fixed atoms never move: no kinetic energy; a fixed-fixed bond's potential is a constant, left out.
"""
from __future__ import annotations

import numpy as np

from .laws import COLLISION_DISTANCE, bond_potential, contact_potential, plane_potential


def bond_energy(model, x: np.ndarray) -> float:
    if model.n_bonds == 0:
        return 0.0
    b = model.bonds
    s = np.linalg.norm(x[b[:, 1]] - x[b[:, 0]], axis=1)
    u = bond_potential(s, model.bond_rest, model.bond_law)
    if model.fixed.any():  # fixed-fixed bonds: a constant (the kernels drop them)
        u = u[~(model.fixed[b[:, 0]] & model.fixed[b[:, 1]])]
    return float(u.sum()) / model.tau


def plane_energy(model, x: np.ndarray) -> float:
    """The planes' potential over the moving atoms."""
    if model.plane_point.shape[0] == 0:
        return 0.0
    xm = x[~model.fixed]
    s = np.einsum("apd,pd->ap", xm[:, None, :] - model.plane_point[None, :, :], model.plane_normal)
    return float(plane_potential(s).sum()) / model.tau


def collision_energy(model, x: np.ndarray, pairs: np.ndarray) -> float:
    """Collision potential over candidate pairs (i < k) allowed to collide."""
    if pairs.size == 0:
        return 0.0
    s = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
    s = s[s < COLLISION_DISTANCE]
    return float(contact_potential(s).sum()) / model.tau


def gravity_energy(model, x: np.ndarray) -> float:
    """-g . x summed over the (unit-mass) atoms; exactly 0.0 without gravity."""
    if not model.gravity.any():
        return 0.0
    return -float(x.sum(axis=0) @ model.gravity)


def potential_energy(model, x: np.ndarray, pairs: np.ndarray) -> float:
    """Bond + contact + gravity + plane potentials (the terms a scene lacks are exactly 0.0)."""
    return bond_energy(model, x) + collision_energy(model, x, pairs) + gravity_energy(model, x) + plane_energy(model, x)


ENERGY_TERMS = ("kinetic", "bond", "contact", "gravity", "plane")


def energy_terms(model, x: np.ndarray, v: np.ndarray, pairs: np.ndarray) -> dict:
    """{term: value} for ENERGY_TERMS; their sum in that order is the energy."""
    return dict(kinetic=kinetic_energy(v, model.fixed), bond=bond_energy(model, x),
                contact=collision_energy(model, x, pairs), gravity=gravity_energy(model, x),
                plane=plane_energy(model, x))


def kinetic_energy(v: np.ndarray, fixed: np.ndarray | None = None) -> float:
    """Sum of v^2 / 2 (unit masses); fixed (Model.fixed) atoms' rows left out (they never move)."""
    if fixed is not None and fixed.any():
        v = v[~fixed]
    return 0.5 * float(np.einsum("ij,ij->", v, v))


def momentum(v: np.ndarray) -> np.ndarray:
    return v.sum(axis=0)
