"""Atoms passing where the laws should stop them: through a plane, through each other, or starting deep inside
each other. One set of criteria for the study's `slip` failure and for the warnings of `run` and `sim`.

Between two checks (positions x_prev, then x):
  bond       a bonded pair's separation turned by more than 90 degrees;
  collision  a colliding pair (a declared pair, or one World.neighbor_pairs lists at either check,
             moving-fixed pairs included) closer than 2 at either check whose separation turned by more
             than 90 degrees;
  skipped    such a pair, in contact at neither check, whose straight path between them passes within
             one radius (a collision stepped over);
  plane      a moving atom in front of a plane at the last check and on or behind it now (a plane is
             one-sided: nothing pushes it back);
  watch      a declared watch pair's separation changed sign along its initial direction (head-on scenes).
And at the start:
  overlap    two atoms that may collide start closer than OVERLAP (the contact law then kicks them apart
             at high speed: two atoms 0.3 apart leave at speed ~23);
  behind     a moving atom starts on or behind a plane (it never feels it).
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass

import numpy as np
from numba import njit

OVERLAP = 1.0  # colliding atoms closer than this at the start are reported
_NO_PAIRS = np.zeros((0, 2), dtype=np.int64)


@dataclass(frozen=True)
class Slip:
    """One pass-through (or start overlap): where, when, which atoms (scene order) or plane."""

    kind: str  # "bond" | "collision" | "skipped" | "plane" | "watch" | "overlap" | "behind"
    atoms: tuple
    step: int = 0
    time: float = 0.0
    plane: str = ""
    distance: float = float("nan")  # overlap: the pair's distance at the start

    def _text(self, name) -> str:
        a = [name(i) for i in self.atoms]
        if self.kind == "bond":
            return f"bonded atoms {a[0]} and {a[1]} slipped through each other"
        if self.kind == "collision":
            return f"colliding atoms {a[0]} and {a[1]} went through each other"
        if self.kind == "skipped":
            return f"atoms {a[0]} and {a[1]} skipped their collision (passed within 1 between checks)"
        if self.kind == "plane":
            return f"atom {a[0]} went through plane {self.plane}"
        if self.kind == "watch":
            return f"atoms {a[0]} and {a[1]} passed through each other"
        if self.kind == "behind":
            return f"atom {a[0]} starts on or behind plane {self.plane}, so it never feels it"
        return f"atoms {a[0]} and {a[1]} may collide but start {self.distance:.3g} apart (closer than {OVERLAP:g})"

    @property
    def reason(self) -> str:
        """What happened, in plain atom indices (the study's wording)."""
        return self._text(str)

    def describe(self, model) -> str:
        """One line for a user: the step and time, each atom with its component and index in it."""
        return f"step {self.step} (t={self.time:.6g}): " + self._text(lambda i: f"{i} ({model.atom_name(i)})")

    def as_dict(self, model=None) -> dict:
        out = {"kind": self.kind, "step": self.step, "time": self.time, "atoms": [int(a) for a in self.atoms],
               "plane": self.plane, "reason": self.reason}
        if model is not None:
            out["text"] = self.describe(model)
        return out


def first_overlap(world, threshold: float = OVERLAP) -> Slip | None:
    """The closest pair of atoms that may collide (moving-fixed included), if closer than threshold."""
    pairs = world.neighbor_pairs()
    if not pairs.size:
        return None
    x = world.state.x
    d = x[pairs[:, 1]] - x[pairs[:, 0]]
    r2 = np.einsum("ij,ij->i", d, d)
    j = int(np.argmin(r2))
    if r2[j] >= threshold * threshold:
        return None
    st = world.state
    return Slip("overlap", (int(pairs[j, 0]), int(pairs[j, 1])), st.step, st.time, distance=float(np.sqrt(r2[j])))


def listed_pairs(world) -> np.ndarray:
    """(P, 2) the pairs the collision rules list now (World.neighbor_pairs; none without a rule)."""
    if bool(np.any(world.model.rule != 0)):
        return world.neighbor_pairs()
    return np.zeros((0, 2), dtype=np.int64)


# the kinds the kernels return: none, then what first_slip names
_NONE, _BOND, _COLLISION, _SKIPPED = 0, 1, 2, 3


@njit(cache=True, inline="always")
def _separations(x_prev, x, i, k):
    """(d0.d0, d1.d1, d0.d1, d0.dd, dd.dd) of the separations d0 (at x_prev), d1 (at x), dd = d1 - d0."""
    a0 = x_prev[k, 0] - x_prev[i, 0]
    a1 = x_prev[k, 1] - x_prev[i, 1]
    a2 = x_prev[k, 2] - x_prev[i, 2]
    b0 = x[k, 0] - x[i, 0]
    b1 = x[k, 1] - x[i, 1]
    b2 = x[k, 2] - x[i, 2]
    e0, e1, e2 = b0 - a0, b1 - a1, b2 - a2
    return (a0 * a0 + a1 * a1 + a2 * a2, b0 * b0 + b1 * b1 + b2 * b2, a0 * b0 + a1 * b1 + a2 * b2,
            a0 * e0 + a1 * e1 + a2 * e2, e0 * e0 + e1 * e1 + e2 * e2)


@njit(cache=True, inline="always")
def _crossed(x_prev, x, i, k, skipped):
    """The pair went through each other: closer than 2 at a check and turned by more than 90 degrees, or (skipped)
    in contact at neither check while the straight path between them passed within one radius."""
    r0, r1, turn, toward, dd = _separations(x_prev, x, i, k)
    close = min(r0, r1) < 4.0
    if not skipped:
        return close and turn < 0.0
    if close:
        return False
    s = min(1.0, max(0.0, -toward / max(dd, 1e-300)))
    return r0 + 2.0 * s * toward + s * s * dd < 1.0  # |d0 + s dd|^2


@njit(cache=True)
def _first_crossed(x_prev, x, pairs, skipped):
    """The index of the first pair that crossed (_crossed), or -1."""
    for p in range(pairs.shape[0]):
        if _crossed(x_prev, x, pairs[p, 0], pairs[p, 1], skipped):
            return p
    return -1


@njit(cache=True)
def _first_turned(x_prev, x, bonds):
    """The index of the first bond whose separation turned by more than 90 degrees, or -1."""
    for b in range(bonds.shape[0]):
        if _separations(x_prev, x, bonds[b, 0], bonds[b, 1])[2] < 0.0:
            return b
    return -1


def _first_pair_slip(x_prev, x, bonds, declared, before, now):
    """(kind, i, k) of the first bond that turned by more than 90 degrees, else the first colliding pair (declared,
    then listed at the last check, then now) that crossed, else the first that skipped its collision; kind 0: none."""
    b = _first_turned(x_prev, x, bonds)
    if b >= 0:
        return _BOND, bonds[b, 0], bonds[b, 1]
    for kind, skipped in ((_COLLISION, False), (_SKIPPED, True)):
        for pairs in (declared, before, now):
            p = _first_crossed(x_prev, x, pairs, skipped) if pairs.shape[0] else -1
            if p >= 0:
                return kind, pairs[p, 0], pairs[p, 1]
    return _NONE, -1, -1


def first_slip(world, x_prev: np.ndarray, x: np.ndarray, watch: np.ndarray | None = None,
               watch_dir: np.ndarray | None = None, pairs: np.ndarray | None = None,
               prev_pairs: np.ndarray | None = None) -> Slip | None:
    """The first pass-through between positions x_prev and x (the world's state now), or None.

    pairs: listed_pairs(world) now (computed if None); prev_pairs: listed_pairs at x_prev, checked too, as a
    pair that stepped clean past each other is listed at one of the two checks only."""
    m = world.model
    st = world.state
    now = listed_pairs(world) if pairs is None else pairs
    before = _NO_PAIRS if prev_pairs is None else prev_pairs
    kind, i, k = _first_pair_slip(x_prev, x, m.bonds, m.pairs.reshape(-1, 2), before, now)
    if kind != _NONE:
        return Slip(("", "bond", "collision", "skipped")[kind], (int(i), int(k)), st.step, st.time)
    through = first_plane_slip(world, x_prev, x)
    if through is not None:
        return through
    if watch is not None and watch.size:
        d1 = x[watch[:, 1]] - x[watch[:, 0]]
        bad = np.flatnonzero(np.einsum("ij,ij->i", d1, watch_dir) < 0)
        if bad.size:
            return Slip("watch", tuple(int(a) for a in watch[bad[0]]), st.step, st.time)
    return None


def plane_distances(model, x: np.ndarray) -> np.ndarray:
    """(N, P) signed distance of each atom from each plane (positive on the side atoms live on)."""
    return np.einsum("apd,pd->ap", x[:, None, :] - model.plane_point[None], model.plane_normal)


def first_plane_slip(world, x_prev: np.ndarray, x: np.ndarray) -> Slip | None:
    """A moving atom in front of a plane at x_prev and on or behind it at x (true at any time apart: a plane
    is one-sided, so nothing pushes an atom that got behind it back)."""
    m = world.model
    if not m.plane_point.shape[0]:
        return None
    bad = np.argwhere((plane_distances(m, x_prev) > 0.0) & (plane_distances(m, x) <= 0.0) & ~m.fixed[:, None])
    if not bad.size:
        return None
    i, p = bad[0]
    return Slip("plane", (int(i),), world.state.step, world.state.time, m.plane_names[p])


def first_behind(world) -> Slip | None:
    """A moving atom that starts on or behind a plane: it never feels it (and falls forever under gravity)."""
    m = world.model
    if not m.plane_point.shape[0]:
        return None
    bad = np.argwhere((plane_distances(m, world.state.x) <= 0.0) & ~m.fixed[:, None])
    if not bad.size:
        return None
    i, p = bad[0]
    return Slip("behind", (int(i),), world.state.step, world.state.time, m.plane_names[p])


class SlipWatch:
    """Steps a World and checks it as it goes: how many checks found a slip (each names its first), the first
    and the last.

    Steps come in windows; the last `base` steps of each (tau, or dt when larger) are checked by all the
    criteria (first_slip, as the study checks), and the plane criterion covers the rest of the window (it
    holds at any time apart). The window is `base`, every step checked, while the checks cost at most `share`
    of the stepping time plus `allowance` seconds plus `per_second` of the wall time since the start; beyond
    that it doubles (up to MAX_WINDOW times base), so a big scene pays little and has its pair criteria
    sampled (`checked` says what share of its steps). Within a window the steps go to `step` in one call."""

    MAX_WINDOW = 1 << 20  # the budget decides; this only bounds the doubling

    def __init__(self, world, start: bool = True, share: float = 0.1, allowance: float = 1.0,
                 per_second: float = 0.0):
        self.world = world
        self.share, self.allowance, self.per_second = share, allowance, per_second
        self.base = max(1, int(round(world.model.tau / world.dt)))
        self.window = self.base
        self._left = self.base  # steps left in the current window
        self.count = 0
        self.first: Slip | None = None
        self.last: Slip | None = None
        self.steps = 0
        self.checked_steps = 0
        self.step_seconds = 0.0
        self.check_seconds = 0.0
        self._started = _time.perf_counter()
        self._x = world.state.x.copy()
        self._pairs = listed_pairs(world)  # those at self._x
        if start:
            self._note(first_overlap(world))
            self._note(first_behind(world))

    def _note(self, s: Slip | None) -> Slip | None:
        if s is not None:
            self.count += 1
            self.first = self.first or s
            self.last = s
        return s

    @property
    def checked(self) -> float:
        """The share of the steps taken that every criterion checked (1.0: all)."""
        return self.checked_steps / self.steps if self.steps else 1.0

    def restart(self) -> None:
        """After the state was set from outside (a reset): the next check compares with it."""
        self._x[:] = self.world.state.x
        self._pairs = listed_pairs(self.world)
        self._left = self.base

    def _step(self, step, k: int) -> None:
        t0 = _time.perf_counter()
        step(k)
        self.step_seconds += _time.perf_counter() - t0
        self.steps += k
        self._left -= k

    def _check(self, full: bool) -> Slip | None:
        """Compare the state with the last check's (all criteria, or planes only) and take it as the next's.
        A window's checked steps compare with the pairs listed at their start only when every step is checked
        (listing them once more per window costs as much as the check: a sampled check does without)."""
        t0 = _time.perf_counter()
        w = self.world
        if full:
            pairs = listed_pairs(w)
            s = self._note(first_slip(w, self._x, w.state.x, pairs=pairs, prev_pairs=self._pairs))
            self._pairs = pairs
        else:
            s = self._note(first_plane_slip(w, self._x, w.state.x))
            self._pairs = None
        self._x[:] = w.state.x
        now = _time.perf_counter()
        self.check_seconds += now - t0
        return s

    def advance(self, step, n: int, stop: bool = False) -> Slip | None:
        """step(k) until n steps are done, checking as the windows say; the first slip found in this call
        (with stop, stepping ends there)."""
        found = None
        w = self.world
        end = w.state.step + n
        while w.state.step < end:
            left = end - w.state.step
            if self._left > self.base:  # the window's unchecked part, to where its checked steps begin
                self._step(step, min(left, self._left - self.base))
                if self._left == self.base:
                    s = self._check(full=False)
                    found = found or s
                    if s is not None and stop:
                        break
                continue
            k = min(left, self._left)
            self._step(step, k)
            self.checked_steps += k
            if self._left > 0:
                continue  # the checked steps go on in the next call
            s = self._check(full=True)
            found = found or s
            budget = (self.share * self.step_seconds + self.allowance
                      + self.per_second * (_time.perf_counter() - self._started))
            if self.check_seconds > budget:
                self.window = min(self.MAX_WINDOW * self.base, 2 * self.window)
            self._left = self.window
            if s is not None and stop:
                break
        return found

    def summary(self, model=None) -> dict:
        return {"count": self.count, "first": self.first.as_dict(model) if self.first else None,
                "last": self.last.as_dict(model) if self.last else None, "checked": self.checked}
