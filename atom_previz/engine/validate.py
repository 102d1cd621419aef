"""The scene loaders' checking: where a value comes from (Context, for one-line errors) and the primitive
checkers every loader shares (the scene forms, parts, saved arrays). Every user mistake is a SceneError
with one line: "FILE: key.path: what"."""
from __future__ import annotations

import itertools
import math

import numpy as np

from .sizes import MAX_ATOMS


class SceneError(ValueError):
    """A user error in a scene: the message is one line naming file and key."""


def yaml_error(source: str, e: Exception) -> SceneError:
    mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
    where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
    problem = getattr(e, "problem", None) or str(e)
    return SceneError(f"{source}: not valid YAML{where}: {' '.join(str(problem).split())}")


class Context:
    """Where in the scene a value comes from, for one-line errors."""

    def __init__(self, source: str, path: str = ""):
        self.source = source
        self.path = path

    def at(self, key) -> "Context":
        if isinstance(key, int):
            return Context(self.source, f"{self.path}[{key}]")
        return Context(self.source, f"{self.path}.{key}" if self.path else str(key))

    def error(self, msg: str) -> SceneError:
        where = self.path or "(top level)"
        return SceneError(f"{self.source}: {where}: {msg}")


def kind(v) -> str:
    if v is None:
        return "nothing"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "a list"
    if isinstance(v, dict):
        return "a mapping"
    return type(v).__name__


def mapping(ctx: Context, v, allowed: set[str]) -> dict:
    if not isinstance(v, dict):
        raise ctx.error(f"must be a mapping, got {kind(v)}")
    for k in v:
        if not isinstance(k, str):
            raise ctx.error(f"keys must be strings, got {k!r}")
        if k not in allowed:
            raise ctx.at(k).error(f"unknown key (allowed here: {', '.join(sorted(allowed))})")
    return v


def number(ctx: Context, v, lo=None, hi=None, lo_open=False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ctx.error(f"must be a number, got {kind(v)}")
    try:
        f = float(v)
    except OverflowError:  # an integer beyond float range
        raise ctx.error(f"must be finite, got {v!r}") from None
    if not math.isfinite(f):
        raise ctx.error(f"must be finite, got {v!r}")
    if lo is not None and (f < lo or (lo_open and f == lo)):
        raise ctx.error(f"must be {'>' if lo_open else '>='} {lo:g}, got {v!r}")
    if hi is not None and f > hi:
        raise ctx.error(f"must be <= {hi:g}, got {v!r}")
    return f


def integer(ctx: Context, v, lo=None, hi=None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        if isinstance(v, float) and v.is_integer() and math.isfinite(v):
            v = int(v)
        else:
            raise ctx.error(f"must be an integer, got {kind(v) if not isinstance(v, float) else repr(v)}")
    if lo is not None and v < lo:
        raise ctx.error(f"must be >= {lo}, got {v}")
    if hi is not None and v > hi:
        raise ctx.error(f"must be <= {hi}, got {v}")
    return int(v)


def choice(ctx: Context, v, choices) -> str:
    if not isinstance(v, str) or v not in choices:
        raise ctx.error(f"must be one of {', '.join(choices)}, got {v!r}")
    return v


def string(ctx: Context, v) -> str:
    if not isinstance(v, str):
        raise ctx.error(f"must be a string, got {kind(v)}")
    return v


def vec3(ctx: Context, v, xyz: bool = True) -> np.ndarray:
    """A list of 3 finite numbers; xyz: the error spells them out as [x, y, z] (a point or vector)."""
    if not isinstance(v, list) or len(v) != 3:
        got = kind(v) if not isinstance(v, list) else f"{len(v)} items"
        raise ctx.error(f"must be a list of 3 numbers{' [x, y, z]' if xyz else ''}, got {got}")
    return np.array([number(ctx.at(i), c) for i, c in enumerate(v)])


def vec3_list(ctx: Context, v, n=None) -> np.ndarray:
    if not isinstance(v, list):
        raise ctx.error(f"must be a list of [x, y, z] triples, got {kind(v)}")
    if n is not None and len(v) != n:
        raise ctx.error(f"must have one entry per atom ({n}), got {len(v)}")
    if len(v) > MAX_ATOMS:
        raise ctx.error(f"too many entries ({len(v)}; at most {MAX_ATOMS})")
    try:  # numpy reads numbers (and, as it always has here, numeric strings such as YAML 1.1's 1e5)
        arr = np.array(v, dtype=np.float64)
        if arr.shape == (len(v), 3) and np.isfinite(arr).all() and \
                bool not in set(map(type, itertools.chain.from_iterable(v))):
            return arr.reshape(len(v), 3)
    except (TypeError, ValueError, OverflowError):
        pass
    for i, row in enumerate(v):  # slow path only to name the bad entry
        vec3(ctx.at(i), row)
    return np.array(v, dtype=np.float64).reshape(len(v), 3)


def number_rows(v: list, width: int) -> np.ndarray | None:
    """A list of `width`-number lists (int or float, no bool or string) as a float64 (len, width) array, or None."""
    if not (set(map(type, v)) <= {list} and set(map(len, v)) <= {width}
            and set(map(type, itertools.chain.from_iterable(v))) <= {int, float}):
        return None
    try:
        return np.array(v, dtype=np.float64).reshape(len(v), width)
    except OverflowError:  # an integer beyond float range: the entry-by-entry path names it
        return None


def index(ctx: Context, v, n: int, allow_negative=False) -> int:
    i = integer(ctx, v)
    if allow_negative and -n <= i < 0:
        return i + n
    if not 0 <= i < n:
        raise ctx.error(f"atom index {i} out of range (0..{n - 1})")
    return i


def index_list(ctx: Context, v, n: int, allow_negative=False) -> np.ndarray:
    if v == "all":
        return np.arange(n, dtype=np.int64)
    if not isinstance(v, list) or not v:
        raise ctx.error(f"must be a non-empty list of atom indices or 'all', got {kind(v)}")
    if set(map(type, v)) == {int} and (-n if allow_negative else 0) <= min(v) and max(v) < n:
        idx = np.array(v, dtype=np.int64)
        return idx + n * (idx < 0)
    return np.array([index(ctx.at(i), a, n, allow_negative) for i, a in enumerate(v)], dtype=np.int64)


def finite_rows(fctx: Context, fname: str, key: str, a: np.ndarray) -> np.ndarray:
    bad = first_bad_row(np.isfinite(a))
    if bad >= 0:
        raise fctx.error(f"{fname}: {key}[{bad}]: must be finite, got {a[bad].tolist()}")
    return a


def indices_in_range(fctx: Context, fname: str, key: str, a: np.ndarray, n: int) -> np.ndarray:
    bad = first_bad_row((a >= 0) & (a < n))
    if bad >= 0:
        raise fctx.error(f"{fname}: {key}[{bad}]: atom index {a[bad].tolist()} out of range (0..{n - 1})")
    return a.astype(np.int64)


def first_bad_row(ok: np.ndarray) -> int:
    """The first row (axis 0) where ok is False anywhere, or -1."""
    bad = ~ok.all(axis=tuple(range(1, ok.ndim)))
    return int(np.argmax(bad)) if bad.any() else -1
