"""The atom engine: pure numpy + numba, no ROS. See README for the model."""


def _drop_stale_numba_cache() -> None:
    """numba's on-disk cache checks only each function's own file: a cached kernel that calls an
    edited kernel in another module would keep the old code (or crash). Drop the engine's cache
    whenever a module with kernels (or numba) changed, before any kernel is loaded."""
    import hashlib
    import os
    from pathlib import Path

    from .jit import cache_lock, lock_cache_saves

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


_drop_stale_numba_cache()  # before any kernel module is imported
from .model import BOND_LAWS, INTEGRATORS, Actuator, Component, Model  # noqa: E402
from .scene import SceneError, build_model, load_scene, load_scene_text, packaged_scenes, resolve_scene  # noqa: E402
from .state import Control, State  # noqa: E402
from .world import SimulationError, World  # noqa: E402

__all__ = ["BOND_LAWS", "INTEGRATORS", "Actuator", "Component", "Model", "SceneError", "build_model",
           "load_scene", "load_scene_text", "packaged_scenes", "resolve_scene", "Control", "State",
           "SimulationError", "World"]
