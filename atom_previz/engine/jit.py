"""Compiling one kernel source into several numba kernels (serial and parallel, or one per callee)."""
from __future__ import annotations

import os
import types
from contextlib import contextmanager

from numba import njit

CACHE_LOCK = "numba-save.lock"  # beside each cache index: who holds it may change the cache's files


def _copy(py_func, name: str, globals_: dict):
    f = types.FunctionType(py_func.__code__, globals_, name, py_func.__defaults__, py_func.__closure__)
    f.__qualname__ = py_func.__qualname__ if name == py_func.__name__ else py_func.__qualname__ + name[
        len(py_func.__name__):]
    f.__doc__ = py_func.__doc__
    f.__module__ = py_func.__module__
    return f


def serial_and_parallel(py_func, **options):
    """Compile one kernel source twice: serial and parallel=True.

    The serial copy sees `prange` as plain `range` (numba's serial prange
    loops run slower than range loops); the parallel copy gets its own name
    so numba's on-disk cache keeps the two apart. Both run the same per-atom
    arithmetic in the same order, so their results are bit-identical; only the
    loop over atoms is shared out among threads. Call this after every global
    the kernel uses is defined (the serial copy snapshots the module globals).
    options: more njit options for both copies.
    """
    serial_globals = dict(py_func.__globals__)
    serial_globals["prange"] = range
    serial = _copy(py_func, py_func.__name__, serial_globals)
    clone = _copy(py_func, py_func.__name__ + "_parallel", py_func.__globals__)
    return njit(cache=True, **options)(serial), njit(cache=True, parallel=True, **options)(clone)


def with_globals(py_func, suffix: str, *, options: dict | None = None, **bindings):
    """Compile a copy of py_func named py_func.__name__ + "_" + suffix, with some of its globals rebound
    (e.g. the step kernel a run loop calls, or a constant that picks a variant, which numba then prunes):
    one compiled loop per callee, no dispatch inside it. options: the njit options (default nogil: the node
    steps on a thread of its own while it publishes).
    Call this after every global the function uses is defined (the copy snapshots the module globals)."""
    g = dict(py_func.__globals__)
    g.update(bindings)
    return njit(cache=True, **({"nogil": True} if options is None else options))(
        _copy(py_func, f"{py_func.__name__}_{suffix}", g))


@contextmanager
def cache_lock(folder: str):
    """An exclusive lock on folder/CACHE_LOCK, across processes (released on exit); no-op without fcntl."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, CACHE_LOCK), "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        yield


def lock_cache_saves() -> None:
    """Make numba's on-disk cache safe for several processes compiling the same function at once (a sim and
    its controller, the test workers): numba's save loads the function's index, picks a data file name and
    writes both, so two saves at once can take the same name and leave an index entry pointing at the other
    signature's code. Each save runs under cache_lock of its folder."""
    from numba.core import caching

    cls = caching.IndexDataCacheFile
    if getattr(cls.save, "locked", False):
        return
    unlocked = cls.save

    def save(self, key, data):
        with cache_lock(self._cache_path):
            unlocked(self, key, data)

    save.locked = True
    cls.save = save


_PREPARED = []


def prepare_cache() -> None:
    """What an entry point does once before any kernel runs: lock numba's cache saves (lock_cache_saves) and
    drop the engine's on-disk cache when a module with kernels (or numba) changed. numba's cache checks only
    each function's own file: a cached kernel that calls an edited kernel in another module would keep the
    old code (or crash). Once per process; nothing to do under NUMBA_CACHE_DIR or on a read-only install."""
    if _PREPARED:
        return
    _PREPARED.append(True)
    import hashlib
    from pathlib import Path

    lock_cache_saves()
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    try:
        import numba

        here = Path(__file__).resolve().parent
        digest = hashlib.sha1(numba.__version__.encode())
        for src in sorted(here.glob("*.py")):
            text = src.read_bytes()
            if b"njit" in text or b"namedtuple" in text:  # kernels and their data; editing a loader keeps the cache
                digest.update(src.name.encode() + text)
        cache = here / "__pycache__"
        stamp = cache / "numba-sources.sha1"
        if stamp.exists() and stamp.read_text() == digest.hexdigest():
            return
        with cache_lock(str(cache)):  # no other process saving into the cache meanwhile
            if stamp.exists() and stamp.read_text() == digest.hexdigest():
                return
            for f in list(cache.glob("*.nbi")) + list(cache.glob("*.nbc")):
                f.unlink(missing_ok=True)
            stamp.write_text(digest.hexdigest())
    except OSError:  # a read-only install: numba falls back to its own cache rules
        pass


def use_threads(n: int) -> int:
    """Step with n numba threads in the calling thread (numba's count is per thread), clamped to
    [1, NUMBA_NUM_THREADS]; n = 0: NUMBA_NUM_THREADS (numba's default, every core). Returns the count set."""
    import numba

    n = numba.config.NUMBA_NUM_THREADS if n <= 0 else max(1, min(int(n), numba.config.NUMBA_NUM_THREADS))
    numba.set_num_threads(n)
    return n
