"""Load time of a mesh part filled with ~10^5 atoms (target: < 2 s), against the same atom count
as a `shape` and as a `block` (the generator that needs no filling) from the same run.

    PYTHONPATH=. .venv/bin/python scripts/bench_parts.py [--atoms 100000]
"""
import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from atom_previz.engine import load_scene_text


def timed(text: str, source: str) -> tuple[float, int]:
    t0 = time.perf_counter()
    model = load_scene_text(text, source)
    return time.perf_counter() - t0, model.n_atoms


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--atoms", type=int, default=100_000)
    args = ap.parse_args()
    radius = (args.atoms * 8 / (4 / 3 * np.pi)) ** (1 / 3)  # spacing 2: one atom per 8 volume units
    with tempfile.TemporaryDirectory() as tmp:
        mesh = trimesh.creation.icosphere(subdivisions=4, radius=radius)
        mesh.export(Path(tmp) / "ball.stl")
        scene = Path(tmp) / "scene.yaml"
        load_scene_text("components: [{name: m, shape: {sphere: {radius: 3}}}]", str(scene))  # imports, warm-up
        import atom_previz.engine.parts as parts  # noqa: F401 - trimesh import counted outside the figures
        trimesh.load(str(Path(tmp) / "ball.stl"))
        t_mesh, n_mesh = timed("components: [{name: m, mesh: {file: ball.stl}}]", str(scene))
        t_shape, n_shape = timed(f"components: [{{name: m, shape: {{sphere: {{radius: {radius}}}}}}}]", str(scene))
        side = round(n_mesh ** (1 / 3))
        t_block, n_block = timed(f"components: [{{name: m, block: {{counts: [{side}, {side}, {side}], "
                                 "start: [0, 0, 0], spacing: 2.0}}]", str(scene))
    print(f"mesh part  {len(mesh.faces)} triangles -> {n_mesh} atoms: load {t_mesh:.3f} s (target < 2 s)")
    print(f"sphere     shape -> {n_shape} atoms: load {t_shape:.3f} s")
    print(f"block      -> {n_block} atoms: load {t_block:.3f} s")


if __name__ == "__main__":
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()  # before any kernel runs, as every entry point does
    main()
