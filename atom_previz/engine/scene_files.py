"""A scene's big arrays in NumPy files next to it: `{file: NAME.npz}` read safely, and written back.

Reading never unpickles (allow_pickle=False), and checks every array's header (shape, dtype)
against the scene's limits before its data is read, so a huge or hostile file costs nothing.
"""
from __future__ import annotations

import zipfile
import zlib
from pathlib import Path

import numpy as np

# array kinds: "float" takes any real float or integer dtype (converted to float64 exactly as
# numpy casts), "int" only integer dtypes
FLOAT, INT, TEXT = "float", "int", "text"


def _describe(dtype: np.dtype) -> str:
    return "Python objects (pickled)" if dtype.hasobject else str(dtype)


def read_arrays(ctx, spec, base, wanted: dict, limit: int, same=None) -> tuple[dict, str]:
    """{file: NAME.npz} -> ({name: array}, file name as written); errors through ctx (one line).

    wanted: array name -> (kind, trailing shape (None = any size), required). Arrays not in
    wanted are refused; each array has at most limit rows; the arrays named in same (default:
    all) have the same number of rows.
    """
    if not isinstance(spec, dict) or set(spec) != {"file"} or not isinstance(spec["file"], str) or not spec["file"]:
        raise ctx.error("must be {file: NAME.npz}: a NumPy archive next to the scene file")
    fctx = ctx.at("file")
    name = spec["file"]
    path = Path(name) if Path(name).is_absolute() else Path(base or ".") / name
    if path.is_dir():
        raise fctx.error(f"{name} is a directory, not a .npz file")
    if not path.is_file():
        raise fctx.error(f"{name}: no such file (looked for {path})")
    if not zipfile.is_zipfile(path):
        raise fctx.error(f"{name}: not a .npz archive (truncated, or another kind of file)")
    problem = None
    try:
        with np.load(path, allow_pickle=False) as npz:
            headers = {}
            for key in npz.files:
                with npz.zip.open(key + ".npy") as f:
                    version = np.lib.format.read_magic(f)
                    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
                        np.lib.format.read_array_header_2_0
                    shape, _, dtype = read(f)
                headers[key] = (shape, dtype)
            problem = _check_headers(headers, wanted, limit, wanted if same is None else same)
            if problem is None:
                return {key: _convert(npz[key], wanted[key][0]) for key in wanted if key in headers}, name
    except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as e:
        problem = f"cannot read it as a .npz archive: {' '.join(str(e).split())}"
    raise fctx.error(f"{name}: {problem}")


def _check_headers(headers: dict, wanted: dict, limit: int, same) -> str | None:
    """What is wrong with the arrays' headers, or None."""
    extra = sorted(set(headers) - set(wanted))
    if extra:
        return f"unexpected array(s) {', '.join(extra)} (this key reads {', '.join(wanted)})"
    missing = [k for k, (_, _, required) in wanted.items() if required and k not in headers]
    if missing:
        return f"needs array(s) {', '.join(missing)} (has {', '.join(sorted(headers)) or 'none'})"
    length = None
    for key in wanted:
        if key not in headers:
            continue
        shape, dtype = headers[key]
        kind, trailing, _ = wanted[key]
        if dtype.hasobject or dtype.kind not in {FLOAT: "fiu", INT: "iu", TEXT: "U"}[kind]:
            need = {FLOAT: "real numbers", INT: "integers", TEXT: "strings"}[kind]
            return f"{key} holds {_describe(dtype)}; it must hold {need}"
        if len(shape) != 1 + len(trailing) or any(t is not None and s != t for s, t in zip(shape[1:], trailing)):
            expect = "(" + ", ".join(["N", *("M" if t is None else str(t) for t in trailing)]) \
                + (",)" if not trailing else ")")
            return f"{key} has shape {tuple(shape)}; expected {expect}"
        if shape[0] > limit:
            return f"{key} has {shape[0]} rows (at most {limit})"
        if key in same:
            if length is not None and shape[0] != length[1]:
                return f"{key} has {shape[0]} rows but {length[0]} has {length[1]}"
            length = length or (key, shape[0])
    return None


def _convert(a: np.ndarray, kind: str) -> np.ndarray:
    if kind == FLOAT:
        return np.ascontiguousarray(a, dtype=np.float64)
    return a  # integers keep their dtype: range checks see the stored values (no wrap-around on a cast)


# --------------------------------------------------------------------------- writing
def _scalar(v):
    return float(v) if isinstance(v, (float, np.floating)) else v


def save_scene(model, x: np.ndarray, v: np.ndarray, path, *, time: float | None = None, step: int = 0,
               force: np.ndarray | None = None) -> list[Path]:
    """Write model with state (x, v) after `step` steps at `time` as an explicit scene at path, its arrays in
    .npz files next to it (the folder is made if missing).

    Loading it gives model with x0 = x, v0 = v and everything else that shapes the motion: the same bonds
    (order, rest, law), damping, collision rules, components, actuators (with the point a controller's offsets
    are measured from), fixed atoms, planes, integrator, dt, and the held external forces `force` (e.g. a
    controller's last command), starting at `step` and `time` (default step * dt). Returns the files written.
    """
    import yaml

    from .model import BOND_LAWS, RULE_EXCEPT_BONDED

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stem = path.name[:-len(path.suffix)] if path.suffix else path.name
    files = {"atoms": f"{stem}.atoms.npz", "bonds": f"{stem}.bonds.npz", "collisions": f"{stem}.collisions.npz"}
    n = model.n_atoms
    damping = np.asarray(model.damping, dtype=np.float64)
    uniform_damping = bool(n) and bool((damping == damping[0]).all()) and not np.signbit(damping).any()
    atoms = {"positions": np.ascontiguousarray(x, dtype=np.float64),
             "velocities": np.ascontiguousarray(v, dtype=np.float64)}
    if not uniform_damping:
        atoms["damping"] = damping
    if force is not None and np.any(force):
        atoms["forces"] = np.ascontiguousarray(force, dtype=np.float64)
    laws = np.asarray(model.bond_law, dtype=np.int8)
    one_law = laws.size == 0 or bool((laws == laws[0]).all())
    bonds = {"i": np.asarray(model.bonds[:, 0], dtype=np.int64), "k": np.asarray(model.bonds[:, 1], dtype=np.int64),
             "rest": np.asarray(model.bond_rest, dtype=np.float64)}
    if not one_law:
        bonds["law"] = laws
    scene = {"name": model.name, "description": model.description, "tau": float(model.tau), "dt": float(model.dt),
             "integrator": model.integrator, "steps": int(model.steps),
             "step": int(step), "time": float(step * model.dt if time is None else time),
             "bond_law": BOND_LAWS[int(laws[0])] if laws.size and one_law else "nonlinear",
             "gravity": [float(g) for g in model.gravity], "max_speed": float(model.max_speed),
             "skin": "auto" if model.skin_auto else float(model.skin),
             "atoms": {"file": files["atoms"]}, "bonds": {"file": files["bonds"]}}
    if uniform_damping:
        scene["damping"] = float(damping[0])
    one_group = len(model.components) == 1 and model.components[0].name == "atoms" and model.self_gap[0] == 1
    written = []
    if one_group and model.rule[0, 0] == RULE_EXCEPT_BONDED and not model.pairs.size:
        scene["collisions"] = "all"
    elif one_group and model.rule[0, 0] == 0 and model.pairs.shape[0] <= 64:
        scene["collisions"] = model.pairs.tolist()
    else:
        coll = {"names": np.array([c.name for c in model.components], dtype=str),
                "stop": np.array([c.stop for c in model.components], dtype=np.int64),
                "rule": np.asarray(model.rule, dtype=np.int8), "self_gap": np.asarray(model.self_gap, dtype=np.int64),
                "pairs": np.asarray(model.pairs, dtype=np.int64).reshape(-1, 2)}
        scene["collisions"] = {"file": files["collisions"]}
        written.append(_savez(path.parent / files["collisions"], coll))
    if model.actuators:  # home: where the actuator started, so a scripted controller keeps its targets
        scene["actuators"] = {a.name: {"atoms": [int(i) for i in a.atoms],
                                       "home": [float(c) for c in (model.x0[a.atoms].mean(axis=0)
                                                                   if a.home is None else a.home)]}
                              for a in model.actuators}
    if model.fixed.any():
        scene["fixed"] = [int(i) for i in np.flatnonzero(model.fixed)]
    if model.plane_names:
        scene["planes"] = [{"name": name, "point": [float(c) for c in p], "normal": [float(c) for c in nrm]}
                           for name, p, nrm in model.planes_list()]
    written.append(_savez(path.parent / files["atoms"], atoms))
    written.append(_savez(path.parent / files["bonds"], bonds))
    path.write_text("# written by `atom_previz run --save-scene`: the state of a run, as a scene that continues it\n"
                    + yaml.safe_dump({k: _scalar(val) for k, val in scene.items()}, sort_keys=False,
                                     default_flow_style=None, width=120))
    return [path, *written]


def _savez(path: Path, arrays: dict) -> Path:
    with open(path, "wb") as f:  # np.savez on a path would append .npz to a name without it
        np.savez(f, **arrays)
    return path
