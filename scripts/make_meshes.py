"""Write the packaged meshes in config/meshes/ (run from the repository root; needs trimesh).

pebble.stl: a closed ellipsoid (semi-axes 5, 4, 3), an icosphere of 320 triangles scaled; with
spacing 2 it fills with about 30 atoms, a small CAD-like part for scenes and tests.
"""
from pathlib import Path

import numpy as np
import trimesh


def pebble() -> trimesh.Trimesh:
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    mesh.apply_transform(np.diag([5.0, 4.0, 3.0, 1.0]))
    return mesh


if __name__ == "__main__":
    out = Path("config/meshes")
    out.mkdir(parents=True, exist_ok=True)
    mesh = pebble()
    assert mesh.is_watertight
    mesh.export(out / "pebble.stl")
    print(f"{out / 'pebble.stl'}: {len(mesh.faces)} triangles, watertight {mesh.is_watertight}")
