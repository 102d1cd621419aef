"""Finding and reading what scenes refer to: the package's config folders, packaged scenes and files, scene
and part files as parsed YAML (engine/scene_yaml.py)."""
from __future__ import annotations

import os
from pathlib import Path

import yaml

from . import scene_yaml
from .validate import SceneError, yaml_error


def config_dirs() -> list[Path]:
    """The package's config/ folders: the source tree's, then installed share/ ones."""
    import sys

    here = Path(__file__).resolve().parent.parent  # .../atom_previz
    dirs = [here.parent / "config"]
    # ament_python install: <prefix>/lib/pythonX.Y/site-packages/atom_previz
    dirs += [parent / "share" / "atom_previz" / "config" for parent in here.parents]
    dirs += [Path(prefix) / "share" / "atom_previz" / "config"
             for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if prefix]
    dirs.append(Path(sys.prefix) / "share" / "atom_previz" / "config")
    out = []
    for d in dirs:
        if d not in out and d.is_dir():
            out.append(d)
    return out


def scene_dirs() -> list[Path]:
    """Where packaged scenes live: config/scenes of config_dirs()."""
    return [d / "scenes" for d in config_dirs() if (d / "scenes").is_dir()]


def packaged_file(relative: str) -> Path | None:
    """A packaged config file (e.g. 'controllers/pusher_mlp.json'), or None."""
    for d in config_dirs():
        if (d / relative).is_file():
            return d / relative
    return None


def packaged_scenes() -> dict[str, Path]:
    """Packaged scene name -> file, from the first directory that has it."""
    found: dict[str, Path] = {}
    for d in scene_dirs():
        for f in sorted(d.glob("*.yaml")):
            found.setdefault(f.stem, f)
    return found


def resolve_scene(spec: str) -> Path:
    """A path to a scene file, or a packaged scene's name."""
    p = Path(spec)
    if p.is_file():
        return p
    scenes = packaged_scenes()
    name = p.stem if p.suffix in (".yaml", ".yml") and not p.parent.parts else spec
    if name in scenes:
        return scenes[name]
    known = ", ".join(sorted(scenes)) or "none found"
    raise SceneError(f"{spec}: no such scene file or packaged scene (packaged: {known})")


def parse_scene_text(text: str, source: str = "<scene>", c: bool = True, rows: bool = True):
    """Scene YAML -> plain data (scene_yaml.parse); c / rows pick its fast layers (same result)."""
    try:
        return scene_yaml.parse(text, c=c, rows=rows)
    except yaml.YAMLError as e:
        raise yaml_error(source, e) from None
    except RecursionError:
        raise SceneError(f"{source}: not valid YAML: nested too deeply") from None


def read_part(path: Path):
    """A part file's parsed YAML (the `use:` of parts.expand)."""
    return parse_scene_text(path.read_text(), str(path))
