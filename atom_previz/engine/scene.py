"""Scene files (YAML) -> validated, immutable Model.

Two layers (see README "Scenes"):
  * the explicit form writes one of the paper's formal models one to one
    (atoms, bonds, collisions, damping, gravity);
  * the components form builds named strings and blocks with bond and
    collision rules, so a scene models no more than it needs.

Every user mistake raises SceneError with one line: "FILE: key.path: what".
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from . import geometry, neighbors, scene_files, sizes, validate
from .parts import expand as expand_parts
from .resources import parse_scene_text, resolve_scene
from .sizes import MAX_ATOMS, MAX_BONDS, MAX_COORD
from .validate import Context, SceneError
from .model import (BOND_LAWS, INTEGRATORS, RULE_ALL, RULE_EXCEPT_BONDED, RULE_NONE, Actuator,
                    Component, Model, csr_rows)

COINCIDENT = 1e-9  # atoms closer than this that bond or collide are refused (Eq. 3/4 divide by |d|^2)

COMMON_KEYS = {"name", "description", "tau", "dt", "integrator", "steps", "bond_law", "gravity",
               "max_speed", "skin", "planes"}  # planes: read by parts.expand before these are checked
# time, step: where a saved run stands (World starts there); fixed: atom indices that never move
EXPLICIT_KEYS = COMMON_KEYS | {"atoms", "bonds", "collisions", "damping", "actuators", "fixed", "time", "step"}
COMPONENTS_KEYS = COMMON_KEYS | {"components", "collide", "links"}
COMPONENT_KEYS = {"name", "string", "block", "positions", "velocity", "atom_velocities", "damping",
                  "bonds", "self_collision", "actuators"}



def load_scene(spec: str | os.PathLike) -> Model:
    """Load a scene file (path or packaged name) into a validated Model."""
    path = resolve_scene(str(spec))
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise SceneError(f"{path}: cannot read scene file: {e}") from None
    return load_scene_text(text, str(path), base=path.parent)


def load_scene_text(text: str, source: str = "<scene>", base: str | os.PathLike | None = None) -> Model:
    """A scene from its YAML text; `{file: ...}` arrays resolve relative to base (default: the working folder),
    parts (`use:`) and meshes relative to base too (default: source's folder)."""
    return build_model(parse_scene_text(text, source), source, base=base)




# --------------------------------------------------------------------------- building


def build_model(data, source: str = "<scene>", base: str | os.PathLike | None = None) -> Model:
    """Validate a parsed scene (dict) and build its Model; `{file: ...}` arrays are read from base."""
    top = validate.Context(source)
    if not isinstance(data, dict):
        raise top.error(f"a scene must be a mapping of keys, got {validate.kind(data)}")
    if "components" in data and "atoms" in data:
        raise top.error("use either 'atoms' (explicit form) or 'components', not both")
    expansion = expand_parts(top, data, max_atoms=MAX_ATOMS, base=base)
    data = expansion.data  # use / pose / shape / mesh / fixed / planes written out as plain components
    if "components" in data:
        validate.mapping(top, data, COMPONENTS_KEYS)
        parts = _components_form(top, data, expansion.where, base)
    elif "atoms" in data:
        validate.mapping(top, data, EXPLICIT_KEYS)
        parts = _explicit_form(top, data, base)
    else:
        raise top.error("a scene needs 'atoms' (explicit form) or 'components'")

    tau = validate.number(top.at("tau"), data.get("tau", 0.01), lo=0.0, lo_open=True)
    dt = validate.number(top.at("dt"), data.get("dt", tau), lo=0.0, lo_open=True)
    integrator = validate.choice(top.at("integrator"), data.get("integrator", "symplectic_euler"), INTEGRATORS)
    steps = validate.integer(top.at("steps"), data.get("steps", 1000), lo=0, hi=10**12)
    gravity = validate.vec3(top.at("gravity"), data.get("gravity", [0.0, 0.0, 0.0]))
    max_speed = validate.number(top.at("max_speed"), data.get("max_speed", 1.0e3), lo=0.0, lo_open=True)
    skin_auto = data.get("skin") == "auto"  # each list build picks the skin (neighbors.auto_skin)
    if isinstance(data.get("skin"), str) and not skin_auto:
        raise top.at("skin").error(f"must be a number or auto, got {data['skin']!r}")
    skin = 0.4 if skin_auto else validate.number(top.at("skin"), data.get("skin", 0.4), lo=0.0, lo_open=True, hi=100.0)
    name = validate.string(top.at("name"), data.get("name", Path(source).stem))
    start_step = validate.integer(top.at("step"), data.get("step", 0), lo=0, hi=10**15)
    start_time = validate.number(top.at("time"), data.get("time", 0.0))
    description = validate.string(top.at("description"), data.get("description", ""))

    x0 = parts["x0"]
    far = np.flatnonzero(np.abs(x0).max(axis=1) > MAX_COORD)
    if far.size:
        where = parts["atoms_ctx"].at(int(far[0])) if "atoms_ctx" in parts else top.at("components")
        raise where.error(f"atom {int(far[0])} starts at {x0[far[0]].tolist()}: coordinates must lie within "
                          f"+-{MAX_COORD:g}")
    fixed = parts["fixed"] if parts.get("fixed") is not None else _fixed_atoms(expansion.fixed, parts["components"])
    for arr in (x0, parts["v0"], parts["bond_rest"], parts["damping"]) + ((parts["force0"],) if parts.get(
            "force0") is not None else ()):
        arr.setflags(write=False)
    model = Model(tau=tau, dt=dt, integrator=integrator, steps=steps, x0=x0, v0=parts["v0"],
                  bonds=parts["bonds"], bond_rest=parts["bond_rest"], bond_law=parts["bond_law"],
                  damping=parts["damping"], gravity=gravity, group=parts["group"],
                  group_index=parts["group_index"], rule=parts["rule"], self_gap=parts["self_gap"],
                  pairs=parts["pairs"], components=tuple(parts["components"]),
                  actuators=tuple(parts["actuators"]), max_speed=max_speed, skin=skin, skin_auto=skin_auto,
                  name=name,
                  source=source, description=description, fixed=fixed,
                  plane_point=expansion.plane_point, plane_normal=expansion.plane_normal,
                  plane_names=expansion.plane_names, start_step=start_step, start_time=start_time,
                  force0=parts.get("force0"), warnings=expansion.warnings,
                  joints=_joints(expansion.joints, parts["components"]), descriptions=expansion.descriptions,
                  models=expansion.models, frames=expansion.frames)
    for arr in (model.bonds, model.bond_law, model.group, model.group_index, model.rule, model.self_gap,
                model.pairs, model.gravity, model.fixed, model.plane_point, model.plane_normal):
        arr.setflags(write=False)
    _check_singularities(model, parts.get("bond_ctx", top.at("bonds")),
                         top.at("components" if "components" in data else "collisions"))
    return model


def _fixed_atoms(fixed, components) -> np.ndarray | None:
    """Per-component fixed flags -> the per-atom array (None: no atom is fixed)."""
    if fixed is None:
        return None
    return np.repeat(np.array(fixed, dtype=bool), [c.count for c in components])


def _bond_law_code(ctx: Context, v) -> int:
    return BOND_LAWS.index(validate.choice(ctx, v, BOND_LAWS))


def _explicit_form(top: Context, data: dict, base) -> dict:
    actx = top.at("atoms")
    atoms = data["atoms"]
    file_damping = None
    if isinstance(atoms, dict) and "file" in atoms:
        arrays, fname = scene_files.read_arrays(actx, atoms, base, {
            "positions": (scene_files.FLOAT, (3,), True), "velocities": (scene_files.FLOAT, (3,), False),
            "damping": (scene_files.FLOAT, (), False), "forces": (scene_files.FLOAT, (3,), False)}, MAX_ATOMS)
        fctx = actx.at("file")
        x0 = validate.finite_rows(fctx, fname, "positions", arrays["positions"])
        pctx = fctx
        n = x0.shape[0]
        if n == 0:
            raise fctx.error(f"{fname}: positions has no rows: a scene needs at least one atom")
        v0 = validate.finite_rows(fctx, fname, "velocities", arrays["velocities"]) if "velocities" in arrays \
            else np.zeros((n, 3))
        force0 = validate.finite_rows(fctx, fname, "forces", arrays["forces"]) if "forces" in arrays else None
        if "damping" in arrays:
            if "damping" in data:
                raise top.at("damping").error(f"given twice: here and as an array in {fname}")
            file_damping = validate.finite_rows(fctx, fname, "damping", arrays["damping"])
            bad = validate.first_bad_row((file_damping >= 0) & (file_damping <= 1))
            if bad >= 0:
                raise fctx.error(f"{fname}: damping[{bad}]: must be in [0, 1], got {file_damping[bad]!r}")
    else:
        atoms = validate.mapping(actx, atoms, {"positions", "velocities", "forces", "file"})
        if "positions" not in atoms:
            raise actx.at("positions").error("required: a list of [x, y, z] (or atoms: {file: NAME.npz})")
        pctx = actx.at("positions")
        x0 = validate.vec3_list(pctx, atoms["positions"])
        n = x0.shape[0]
        if n == 0:
            raise actx.at("positions").error("a scene needs at least one atom")
        v0 = validate.vec3_list(actx.at("velocities"), atoms["velocities"], n) if "velocities" in atoms \
            else np.zeros((n, 3))
        force0 = validate.vec3_list(actx.at("forces"), atoms["forces"], n) if "forces" in atoms else None

    law = _bond_law_code(top.at("bond_law"), data.get("bond_law", "nonlinear"))
    bctx = top.at("bonds")
    raw = data.get("bonds", [])
    if isinstance(raw, dict):
        bonds, rest, laws, bctx = _file_bonds(bctx, raw, base, n, law)
    else:
        bonds, rest = _bond_list(bctx, raw, n)
        laws = np.full(bonds.shape[0], law, dtype=np.int8)

    damping = file_damping if file_damping is not None else _damping(top.at("damping"), data.get("damping", 0.0), n)
    cctx = top.at("collisions")
    coll = data.get("collisions", [])
    rule = np.zeros((1, 1), dtype=np.int8)
    self_gap = np.ones(1, dtype=np.int64)
    pairs = np.zeros((0, 2), dtype=np.int64)
    components = [Component("atoms", 0, n)]
    group, group_index = np.zeros(n, dtype=np.int32), np.arange(n, dtype=np.int64)
    if coll == "all":
        rule[0, 0] = RULE_EXCEPT_BONDED
    elif isinstance(coll, list):
        pairs = _pair_list(cctx, coll, n)
    elif isinstance(coll, dict):
        components, group, group_index, rule, self_gap, pairs = _file_collisions(cctx, coll, base, n)
    else:
        raise cctx.error(f"must be 'all' or a list of [i, k] pairs (or {{file: NAME.npz}}), got {validate.kind(coll)}")

    actuators = []
    if "actuators" in data:
        uctx = top.at("actuators")
        acts = data["actuators"]
        if not isinstance(acts, dict):
            raise uctx.error(f"must be a mapping of name: [atom indices], got {validate.kind(acts)}")
        for name, idx in acts.items():
            if not isinstance(name, str) or not name:
                raise uctx.error(f"actuator names must be non-empty strings, got {name!r}")
            home = None
            if isinstance(idx, dict):  # {atoms: [...], home: [x, y, z]}: a saved run keeps its controller's origin
                validate.mapping(uctx.at(name), idx, {"atoms", "home"})
                if "atoms" not in idx:
                    raise uctx.at(name).at("atoms").error("required: a list of atom indices")
                home = validate.vec3(uctx.at(name).at("home"), idx["home"]) if "home" in idx else None
                idx = idx["atoms"]
                actuators.append(Actuator(name, validate.index_list(uctx.at(name).at("atoms"), idx, n), home))
            else:
                actuators.append(Actuator(name, validate.index_list(uctx.at(name), idx, n)))
    fixed = None
    if "fixed" in data:
        fixed = np.zeros(n, dtype=bool)
        if not isinstance(data["fixed"], list):
            raise top.at("fixed").error(f"must be a list of atom indices, got {validate.kind(data['fixed'])}")
        fixed[validate.index_list(top.at("fixed"), data["fixed"], n)] = True
    return dict(x0=x0, v0=v0, bonds=bonds, bond_rest=rest, bond_law=laws, damping=damping, group=group,
                group_index=group_index, rule=rule, self_gap=self_gap, pairs=pairs, components=components,
                actuators=actuators, bond_ctx=bctx, atoms_ctx=pctx, fixed=fixed, force0=force0)


def _bond_list(bctx: Context, raw, n: int) -> tuple[np.ndarray, np.ndarray]:
    """bonds: [[i, k, r], ...] -> (B, 2) int64 indices, (B,) rest lengths; checked as arrays, named entry by entry."""
    if not isinstance(raw, list):
        raise bctx.error(f"must be a list of [i, k, r] or {{file: NAME.npz}}, got {validate.kind(raw)}")
    if len(raw) > MAX_BONDS:
        raise bctx.error(f"too many bonds ({len(raw)}; at most {MAX_BONDS})")
    a = validate.number_rows(raw, 3)
    if a is not None:
        ik, r = a[:, :2], a[:, 2]
        if (np.isfinite(a).all() and (ik == np.floor(ik)).all() and (ik >= 0).all() and (ik < n).all()
                and (ik[:, 0] != ik[:, 1]).all() and (r >= 0).all()):
            return ik.astype(np.int64), r.copy()
    bonds = np.zeros((len(raw), 2), dtype=np.int64)
    rest = np.zeros(len(raw))
    for b, entry in enumerate(raw):  # the first bad entry, named
        ectx = bctx.at(b)
        if not isinstance(entry, list) or len(entry) != 3:
            raise ectx.error("must be [i, k, r]: two atom indices and a rest length")
        i = validate.index(ectx.at(0), entry[0], n)
        k = validate.index(ectx.at(1), entry[1], n)
        if i == k:
            raise ectx.error(f"an atom cannot bond to itself (atom {i})")
        bonds[b] = i, k
        rest[b] = validate.number(ectx.at(2), entry[2], lo=0.0)
    return bonds, rest


def _pair_list(cctx: Context, coll: list, n: int) -> np.ndarray:
    """collisions: [[i, k], ...] -> (P, 2) int64; checked as an array, named entry by entry."""
    a = validate.number_rows(coll, 2)
    if a is not None and np.isfinite(a).all() and (a == np.floor(a)).all() and (a >= 0).all() and (a < n).all() \
            and (a[:, 0] != a[:, 1]).all():
        return a.astype(np.int64)
    pairs = np.zeros((len(coll), 2), dtype=np.int64)
    for p, entry in enumerate(coll):
        ectx = cctx.at(p)
        if not isinstance(entry, list) or len(entry) != 2:
            raise ectx.error("must be [i, k]: two atom indices")
        i = validate.index(ectx.at(0), entry[0], n)
        k = validate.index(ectx.at(1), entry[1], n)
        if i == k:
            raise ectx.error(f"an atom cannot collide with itself (atom {i})")
        pairs[p] = i, k
    return pairs


def _file_bonds(bctx: Context, spec, base, n: int, law: int):
    """bonds: {file: NAME.npz} with arrays i, k (integers), rest and optional law (0 nonlinear, 1 linear)."""
    arrays, fname = scene_files.read_arrays(bctx, spec, base, {
        "i": (scene_files.INT, (), True), "k": (scene_files.INT, (), True), "rest": (scene_files.FLOAT, (), True),
        "law": (scene_files.INT, (), False)}, MAX_BONDS)
    fctx = bctx.at("file")
    i = validate.indices_in_range(fctx, fname, "i", arrays["i"], n)
    k = validate.indices_in_range(fctx, fname, "k", arrays["k"], n)
    bad = validate.first_bad_row(i != k)
    if bad >= 0:
        raise fctx.error(f"{fname}: bond {bad}: an atom cannot bond to itself (atom {int(i[bad])})")
    rest = validate.finite_rows(fctx, fname, "rest", arrays["rest"])
    bad = validate.first_bad_row(rest >= 0)
    if bad >= 0:
        raise fctx.error(f"{fname}: rest[{bad}]: must be >= 0, got {rest[bad]!r}")
    laws = np.full(i.shape[0], law, dtype=np.int8)
    if "law" in arrays:
        bad = validate.first_bad_row((arrays["law"] >= 0) & (arrays["law"] < len(BOND_LAWS)))
        if bad >= 0:
            raise fctx.error(f"{fname}: law[{bad}]: must be 0 (nonlinear) or 1 (linear), got {arrays['law'][bad]}")
        laws = arrays["law"].astype(np.int8)
    return np.stack([i, k], axis=1), rest, laws, fctx


def _file_collisions(cctx: Context, spec, base, n: int):
    """collisions: {file: NAME.npz}: components (names, stop), their rule matrix, self_gap, declared pairs."""
    arrays, fname = scene_files.read_arrays(cctx, spec, base, {
        "names": (scene_files.TEXT, (), True), "stop": (scene_files.INT, (), True),
        "rule": (scene_files.INT, (None,), True), "self_gap": (scene_files.INT, (), True),
        "pairs": (scene_files.INT, (2,), False)}, MAX_ATOMS, same=("names", "stop", "rule", "self_gap"))
    fctx = cctx.at("file")
    names, stop, rule, gap = (arrays[k] for k in ("names", "stop", "rule", "self_gap"))
    g = names.shape[0]
    if g == 0 or rule.shape != (g, g):
        raise fctx.error(f"{fname}: needs at least one component and rule of shape ({g}, {g}), got {rule.shape}")
    if len(set(names.tolist())) != g or not all(names.tolist()):
        raise fctx.error(f"{fname}: names must be non-empty and unique")
    if not ((np.diff(stop) > 0).all() and stop[0] > 0 and stop[-1] == n):
        raise fctx.error(f"{fname}: stop must rise strictly and end at the atom count {n}, got {stop.tolist()[:8]}")
    if not ((rule >= 0) & (rule <= RULE_EXCEPT_BONDED)).all() or not (rule == rule.T).all():
        raise fctx.error(f"{fname}: rule must be symmetric with codes 0 (none), 1 (all), 2 (except bonded)")
    if not (gap >= 1).all():
        raise fctx.error(f"{fname}: self_gap must be >= 1, got {gap.tolist()[:8]}")
    pairs = validate.indices_in_range(fctx, fname, "pairs", arrays.get("pairs", np.zeros((0, 2), dtype=np.int64)), n)
    bad = validate.first_bad_row(pairs[:, 0] != pairs[:, 1])
    if bad >= 0:
        raise fctx.error(f"{fname}: pairs[{bad}]: an atom cannot collide with itself (atom {int(pairs[bad, 0])})")
    start = np.concatenate([[0], stop[:-1]]).astype(np.int64)
    counts = (stop - start).astype(np.int64)
    group = np.repeat(np.arange(g, dtype=np.int32), counts)
    group_index = np.arange(n, dtype=np.int64) - np.repeat(start, counts)
    components = [Component(str(nm), int(a), int(b)) for nm, a, b in zip(names.tolist(), start, stop)]
    return components, group, group_index, rule.astype(np.int8), gap.astype(np.int64), pairs


def _damping(ctx: Context, v, n: int) -> np.ndarray:
    if isinstance(v, list):
        if len(v) != n:
            raise ctx.error(f"must be one number or one per atom ({n}), got {len(v)}")
        a = validate.number_rows([v], n)
        if a is not None and np.isfinite(a).all() and (a >= 0).all() and (a <= 1).all():
            return a[0].copy()
        return np.array([validate.number(ctx.at(i), m, lo=0.0, hi=1.0) for i, m in enumerate(v)])
    return np.full(n, validate.number(ctx, v, lo=0.0, hi=1.0))


# --- components form ---------------------------------------------------------


def _too_many_bonds(ctx: Context, count: int, room: int, exact: bool, within: float | None = None) -> SceneError:
    """The refusal of a bond rule over the scene's room: the count, its memory, what would fit."""
    budget = sizes.memory_budget()
    limit = (f"at most {room} fit: the bond limit {MAX_BONDS}" if room < budget // sizes.BYTES_PER_BOND
             else f"at most {room} fit in the memory budget {sizes.human(budget)} ({sizes.MEMORY_ENV} sets it)")
    fit = 1.02 * count / max(room, 1)  # with a margin: the estimate and the lattice's edges move a little
    # at a fixed lattice spacing bonds grow as within^3; at a fixed within as spacing^-6 (atoms^2 per volume)
    hint = (f"within {within / fit ** (1 / 3):.3g}, or a spacing {fit ** (1 / 6):.3f} times as large, would fit"
            if within is not None else "use 'within' for large parts")
    held = sizes.human(count * sizes.BYTES_PER_BOND)
    return ctx.error(f"gives {count if exact else f'about {count:.3g}'} bonds ({held}); {limit} with the scene's "
                     f"other bonds; {hint}")


def _component_bonds(ctx: Context, spec, x: np.ndarray, ordered: bool, default_law: int, room: int = MAX_BONDS):
    """Bond rules of one component -> (pairs (B, 2) local indices, rest (B,), law (B,)); more than room bonds
    are refused before they are listed."""
    n = x.shape[0]
    none = (np.zeros((0, 2), dtype=np.int64), np.zeros(0), np.zeros(0, dtype=np.int8))
    if spec is None or spec == "none":
        return none
    if spec == "rigid":
        spec = {"rigid": True}
    if not isinstance(spec, dict):
        raise ctx.error("must be 'none', 'rigid' or a mapping with one of nearest, rigid, within; "
                        f"got {validate.kind(spec)}")
    validate.mapping(ctx, spec, {"nearest", "rigid", "within", "rest", "law"})
    rules = [k for k in ("nearest", "rigid", "within") if k in spec]
    if len(rules) != 1:
        raise ctx.error("needs exactly one of nearest (k neighbours along the string), rigid (all pairs) "
                        "or within (pairs closer than a distance)")
    rule = rules[0]
    if rule == "nearest":
        if not ordered:
            raise ctx.at("nearest").error("only a 'string' or 'positions' has an order along it; "
                                          "use 'within' for a block")
        k = validate.integer(ctx.at("nearest"), spec["nearest"], lo=1, hi=max(1, n - 1))
        pairs = np.concatenate([np.stack([np.arange(n - j), np.arange(j, n)], axis=1) for j in range(1, k + 1)
                                if j < n] or [none[0]])
    elif rule == "rigid":
        if spec["rigid"] is not True:
            raise ctx.at("rigid").error("must be true")
        if n * (n - 1) // 2 > room:
            raise _too_many_bonds(ctx.at("rigid"), n * (n - 1) // 2, room, True)
        i, k = np.triu_indices(n, 1)
        pairs = np.stack([i, k], axis=1).astype(np.int64)
    else:
        d = validate.number(ctx.at("within"), spec["within"], lo=0.0, lo_open=True)
        try:
            pairs = neighbors.pairs_within(x, d, max_pairs=room)
        except neighbors.TooManyPairs as e:
            raise _too_many_bonds(ctx.at("within"), e.count, room, e.exact, within=d) from None
    pairs = pairs.astype(np.int64).reshape(-1, 2)
    if "rest" in spec:
        rest = np.full(pairs.shape[0], validate.number(ctx.at("rest"), spec["rest"], lo=0.0))
    else:
        rest = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
    law = _bond_law_code(ctx.at("law"), spec["law"]) if "law" in spec else default_law
    return pairs, rest, np.full(pairs.shape[0], law, dtype=np.int8)


def _self_collision(ctx: Context, spec) -> tuple[int, int]:
    """-> (rule code, min index gap) within one component."""
    if spec is None or spec == "none":
        return RULE_NONE, 1
    if spec == "all":
        return RULE_ALL, 1
    if spec == "except_bonded":
        return RULE_EXCEPT_BONDED, 1
    if isinstance(spec, dict):
        validate.mapping(ctx, spec, {"min_gap", "except_bonded"})
        if "min_gap" not in spec:
            raise ctx.at("min_gap").error("required: pairs collide only when their index gap is at least this")
        gap = validate.integer(ctx.at("min_gap"), spec["min_gap"], lo=1)
        eb = spec.get("except_bonded", False)
        if not isinstance(eb, bool):
            raise ctx.at("except_bonded").error(f"must be true or false, got {validate.kind(eb)}")
        return (RULE_EXCEPT_BONDED if eb else RULE_ALL), gap
    raise ctx.error(f"must be none, all, except_bonded or {{min_gap: g}}, got {spec!r}")


def _components_form(top: Context, data: dict, where=None, base=None) -> dict:
    cctx = top.at("components")
    comps = data["components"]
    if not isinstance(comps, list) or not comps:
        raise cctx.error(f"must be a non-empty list of components, got {validate.kind(comps)}")
    default_law = _bond_law_code(top.at("bond_law"), data.get("bond_law", "nonlinear"))
    xs, vs, damp, groups, gidx, bonds, rests, laws = [], [], [], [], [], [], [], []
    components, actuators, names = [], [], {}
    try:
        room = sizes.bond_room(sizes.memory_budget(), MAX_BONDS)  # bonds the scene may hold
    except sizes.BudgetError as e:
        raise SceneError(str(e)) from None
    self_rules = []
    offset = 0
    for c, comp in enumerate(comps):
        ctx = cctx.at(c)
        validate.mapping(ctx, comp, COMPONENT_KEYS)
        if "name" not in comp:
            raise ctx.at("name").error("required: every component has a name")
        name = validate.string(ctx.at("name"), comp["name"])
        if not name or name in names:
            raise ctx.at("name").error(f"component names must be non-empty and unique, got {name!r}")
        names[name] = c
        ctx = validate.Context(*where[c]) if where else validate.Context(top.source, f"components[{c}]({name})")
        x = geometry.plain_atoms(ctx, comp, base)
        n = x.shape[0]
        if offset + n > MAX_ATOMS:
            raise ctx.error(f"the scene has more than {MAX_ATOMS} atoms")
        v = np.tile(validate.vec3(ctx.at("velocity"), comp.get("velocity", [0.0, 0.0, 0.0])), (n, 1))
        if "atom_velocities" in comp:
            avctx = ctx.at("atom_velocities")
            av = comp["atom_velocities"]
            if not isinstance(av, dict):
                raise avctx.error(f"must be a mapping of atom index: [vx, vy, vz], got {validate.kind(av)}")
            for a, vel in av.items():
                v[validate.index(avctx, a, n, allow_negative=True)] = validate.vec3(avctx.at(str(a)), vel)
        damp.append(np.full(n, validate.number(ctx.at("damping"), comp.get("damping", 0.0), lo=0.0, hi=1.0)))
        pairs, rest, law = _component_bonds(ctx.at("bonds"), comp.get("bonds"), x, "block" not in comp, default_law,
                                            room - sum(b.shape[0] for b in bonds))
        bonds.append(pairs + offset)
        rests.append(rest)
        laws.append(law)
        self_rules.append(_self_collision(ctx.at("self_collision"), comp.get("self_collision")))
        if "actuators" in comp:
            uctx = ctx.at("actuators")
            acts = comp["actuators"]
            if not isinstance(acts, dict):
                raise uctx.error(f"must be a mapping of name: [atom indices] or 'all', got {validate.kind(acts)}")
            for aname, idx in acts.items():
                if not isinstance(aname, str) or not aname:
                    raise uctx.error(f"actuator names must be non-empty strings, got {aname!r}")
                actuators.append(Actuator(f"{name}/{aname}",
                                          validate.index_list(uctx.at(aname), idx, n, allow_negative=True) + offset))
        xs.append(x)
        vs.append(v)
        groups.append(np.full(n, c, dtype=np.int32))
        gidx.append(np.arange(n, dtype=np.int64))
        components.append(Component(name, offset, offset + n))
        offset += n

    g = len(comps)
    rule = np.zeros((g, g), dtype=np.int8)
    self_gap = np.ones(g, dtype=np.int64)
    for c, (r, gap) in enumerate(self_rules):
        rule[c, c] = r
        self_gap[c] = gap
    coll = data.get("collide", "all")
    colctx = top.at("collide")
    if coll == "all":
        for a in range(g):
            for b in range(g):
                if a != b:
                    rule[a, b] = RULE_EXCEPT_BONDED
    elif coll == "none":
        pass
    elif isinstance(coll, list):
        for p, entry in enumerate(coll):
            ectx = colctx.at(p)
            if not isinstance(entry, list) or len(entry) != 2:
                raise ectx.error("must be [componentA, componentB]")
            a, b = (_component_index(ectx.at(q), e, names) for q, e in enumerate(entry))
            if a == b:
                raise ectx.error("use the component's self_collision for collisions within one component")
            rule[a, b] = rule[b, a] = RULE_EXCEPT_BONDED
    else:
        raise colctx.error(f"must be 'all', 'none' or a list of [componentA, componentB], got {validate.kind(coll)}")

    if "links" in data:
        lctx = top.at("links")
        links = data["links"]
        if not isinstance(links, list):
            raise lctx.error("must be a list of [componentA, i, componentB, k] or [.., rest], "
                             f"got {validate.kind(links)}")
        xall = np.concatenate(xs)
        lb, lr = [], []
        for p, entry in enumerate(links):
            ectx = lctx.at(p)
            if not isinstance(entry, list) or len(entry) not in (4, 5):
                raise ectx.error("must be [componentA, i, componentB, k] or [componentA, i, componentB, k, rest]")
            a = _component_index(ectx.at(0), entry[0], names)
            b = _component_index(ectx.at(2), entry[2], names)
            ca, cb = components[a], components[b]
            i = ca.start + validate.index(ectx.at(1), entry[1], ca.count, allow_negative=True)
            k = cb.start + validate.index(ectx.at(3), entry[3], cb.count, allow_negative=True)
            if i == k:
                raise ectx.error("an atom cannot bond to itself")
            lb.append((i, k))
            lr.append(validate.number(ectx.at(4), entry[4], lo=0.0) if len(entry) == 5
                      else float(np.linalg.norm(xall[k] - xall[i])))
        bonds.append(np.array(lb, dtype=np.int64).reshape(-1, 2))
        rests.append(np.array(lr, dtype=np.float64))
        laws.append(np.full(len(lb), default_law, dtype=np.int8))

    return dict(x0=np.concatenate(xs), v0=np.concatenate(vs), bonds=np.concatenate(bonds).astype(np.int64),
                bond_rest=np.concatenate(rests).astype(np.float64), bond_law=np.concatenate(laws).astype(np.int8),
                damping=np.concatenate(damp), group=np.concatenate(groups), group_index=np.concatenate(gidx),
                rule=rule, self_gap=self_gap, pairs=np.zeros((0, 2), dtype=np.int64), components=components,
                actuators=actuators, bond_ctx=cctx)


def _component_index(ctx: Context, v, names: dict) -> int:
    if not isinstance(v, str) or v not in names:
        raise ctx.error(f"no component named {v!r} (components: {', '.join(names)})")
    return names[v]


# --------------------------------------------------------------------------- singularities


def _check_singularities(model: Model, bond_ctx: Context, collide_ctx: Context) -> None:
    """Eq. 3 and 4 divide by |d|^2: refuse coincident atoms that bond or may collide."""
    x = model.x0
    if model.n_bonds:
        d2 = ((x[model.bonds[:, 1]] - x[model.bonds[:, 0]]) ** 2).sum(axis=1)
        bad = np.flatnonzero(d2 < COINCIDENT ** 2)
        if bad.size:
            i, k = (int(a) for a in model.bonds[bad[0]])
            raise bond_ctx.error(f"atoms {i} ({model.atom_name(i)}) and {k} ({model.atom_name(k)}) are bonded but "
                                 f"start at the same position "
                                 f"{x[i].tolist()} (Eq. 3 divides by their distance squared)")

    # allowed pairs closer than COINCIDENT, found on the cell grid alone (no neighbour list: a
    # 10^6-atom scene must not pay a World's memory to load)
    n = model.n_atoms
    b, p = model.bonds, model.pairs
    bond_start, bond_other = csr_rows(n, np.concatenate([b[:, 0], b[:, 1]]).astype(np.int64),
                                  np.concatenate([b[:, 1], b[:, 0]]).astype(np.int64))
    pair_start, pair_other = csr_rows(n, np.concatenate([p[:, 0], p[:, 1]]).astype(np.int64),
                                  np.concatenate([p[:, 1], p[:, 0]]).astype(np.int64))
    members = np.flatnonzero(model.collidable).astype(np.int64)
    i, k = neighbors.first_close_pair(np.ascontiguousarray(x), members, COINCIDENT, model.group, model.group_index,
                                      model.rule, model.self_gap, bond_start, bond_other, pair_start, pair_other,
                                      np.zeros(neighbors.cell_capacity(members.shape[0]) + 1, dtype=np.int32),
                                      np.zeros(members.shape[0], dtype=np.int32), np.zeros(neighbors.GRID_SIZE))
    if i >= 0:
        i, k = int(i), int(k)
        raise collide_ctx.error(
            f"atoms {i} ({model.atom_name(i)}) and {k} ({model.atom_name(k)}) may collide but start at the same "
            f"position {x[i].tolist()} "
            "(Eq. 4 divides by their distance squared)")


def _joints(specs, components) -> tuple:
    """The robots' joints (parts.expand) with their components' atom indices."""
    from .joints import AtomJoint

    span = {c.name: np.arange(c.start, c.stop) for c in components}

    def atoms(names):
        return np.concatenate([span[n] for n in names]) if names else np.zeros(0, dtype=np.int64)

    return tuple(AtomJoint(j["name"], j["type"], span[j["parent"]], span[j["child"]], np.asarray(j["axis"]),
                           np.asarray(j["point"]), float(j["q0"]), j["lower"], j["upper"],
                           carried=atoms(j["carried"]), axle=span[j["axle"]], robot=atoms(j["robot"]),
                           mimic=j["mimic"], hold=j["hold"], bandwidth=j["bandwidth"], max_effort=j["max_effort"],
                           max_velocity=j["max_velocity"], unit=j["unit"])
                 for j in specs)
