"""`scenes`: list the packaged scenes."""
from __future__ import annotations


def add_arguments(p) -> None:
    p.add_argument("--paths", action="store_true", help="print each scene's file path too")


def main(args) -> int:
    from atom_previz.engine import SceneError, load_scene, packaged_scenes

    for name, path in packaged_scenes().items():
        try:
            m = load_scene(path)
            line = f"{name:36s} {m.n_atoms:6d} atoms  {m.description}"
        except SceneError as e:
            line = f"{name:36s} (invalid: {e})"
        print(line + (f"  [{path}]" if args.paths else ""))
    return 0
