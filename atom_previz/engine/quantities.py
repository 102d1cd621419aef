"""Conserved and monitored quantities: energies and momentum (unit-mass atoms).

The energy is E = kinetic + bond + contact + gravity, the terms of ENERGY_TERMS:
  kinetic         sum |v|^2 / 2
  nonlinear bond  U(s) = ((s^2 - r^2)/2 - r^2 ln(s/r)) / tau   (Eq. 3)
  linear bond     U(s) = (s - r)^2 / (2 tau)
  contact         U(s) = ((s^2 - 4)/2 - 4 ln(s/2)) / tau for s < 2, else 0   (Eq. 4)
  gravity         -g . x per atom
Each potential's gradient is minus its acceleration (J / tau, or g), so E is conserved
by the exact motion without damping or external forces. The potentials are laws.bond_potential
and laws.contact_potential, next to the laws whose work they are.
"""
from __future__ import annotations

import numpy as np

from .laws import COLLISION_DISTANCE, bond_potential, contact_potential


def bond_energy(model, x: np.ndarray) -> float:
    if model.n_bonds == 0:
        return 0.0
    b = model.bonds
    s = np.linalg.norm(x[b[:, 1]] - x[b[:, 0]], axis=1)
    u = bond_potential(s, model.bond_rest, model.bond_law)
    return float(u.sum()) / model.tau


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
    """Bond + contact + gravity potentials (without gravity: the sum of the first two, bit for bit)."""
    return bond_energy(model, x) + collision_energy(model, x, pairs) + gravity_energy(model, x)


ENERGY_TERMS = ("kinetic", "bond", "contact", "gravity")


def energy_terms(model, x: np.ndarray, v: np.ndarray, pairs: np.ndarray) -> dict:
    """{term: value} for ENERGY_TERMS; their sum in that order is the energy."""
    return dict(kinetic=kinetic_energy(v), bond=bond_energy(model, x), contact=collision_energy(model, x, pairs),
                gravity=gravity_energy(model, x))


def kinetic_energy(v: np.ndarray) -> float:
    return 0.5 * float(np.einsum("ij,ij->", v, v))


def momentum(v: np.ndarray) -> np.ndarray:
    return v.sum(axis=0)
