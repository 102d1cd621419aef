"""What a scene will cost before it is built: the memory its atoms and bonds take, and the budget bonds get.

The figures are what a loaded scene holds per atom and per bond (Model + World), so a refusal can say how
much memory the scene would have taken and what would fit.
"""
from __future__ import annotations

import os

BYTES_PER_ATOM = 300  # Model + World per atom, stepped (the 10^6-atom block: 257-281 B/atom, make bench)
# per bond: the Model's bonds, rest, law (25 B) and the World's rows both ways and once each (84 B),
# plus what building them holds for a moment (about 50 B)
BYTES_PER_BOND = 160
MEMORY_ENV = "ATOM_PREVIZ_MEMORY"  # the budget: bytes, with K/M/G/T, or a share of RAM such as 40%
DEFAULT_SHARE = 0.25

MAX_ATOMS = 20_000_000  # atoms a scene may hold
MAX_BONDS = 50_000_000  # bonds a scene may hold
MAX_COORD = 1e9  # |coordinate| limit at load: keeps cell grids and distances far from overflow


class BudgetError(ValueError):
    """ATOM_PREVIZ_MEMORY does not say an amount of memory."""


def physical_memory() -> int:
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 8 << 30


def memory_budget() -> int:
    """Bytes a scene's bonds may take: ATOM_PREVIZ_MEMORY, or a quarter of the machine's memory."""
    text = os.environ.get(MEMORY_ENV, "").strip()
    if not text:
        return int(DEFAULT_SHARE * physical_memory())
    try:
        if text.endswith("%"):
            share = float(text[:-1]) / 100.0
            if not 0 < share <= 1:
                raise ValueError
            return int(share * physical_memory())
        unit = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}.get(text[-1].upper(), 1)
        value = float(text[:-1] if unit > 1 else text)
        if not value > 0:
            raise ValueError
        return int(value * unit)
    except ValueError:
        raise BudgetError(f"{MEMORY_ENV}={text!r}: must be an amount of memory such as 8G or 2500M, or a share "
                          "of RAM such as 40%") from None


def human(n_bytes: float) -> str:
    """'4.8 GB'."""
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n_bytes >= size:
            return f"{n_bytes / size:.3g} {unit}"
    return f"{n_bytes:.0f} B"


def bond_room(budget: int, max_bonds: int) -> int:
    """How many bonds a scene may hold: the bond limit, or what the memory budget holds."""
    return min(max_bonds, budget // BYTES_PER_BOND)
