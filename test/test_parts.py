"""Parts (engine/parts.py through load_scene): use, pose, shape, mesh, fixed, planes.

Each layer is checked against the explicit form: the scene written with the new
keys and the same atoms, bonds and rules written out give the same model."""
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from atom_previz.engine import SceneError, World, load_scene
from atom_previz.engine.parts import MAX_DEPTH, rpy_matrix

RPY = [0.3, -0.7, 1.9]


def write(path, text):
    path.write_text(textwrap.dedent(text))
    return path


def hand_rpy(roll, pitch, yaw):
    rx = np.array([[1, 0, 0], [0, math.cos(roll), -math.sin(roll)], [0, math.sin(roll), math.cos(roll)]])
    ry = np.array([[math.cos(pitch), 0, math.sin(pitch)], [0, 1, 0], [-math.sin(pitch), 0, math.cos(pitch)]])
    rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    return rz @ ry @ rx


def same_model(a, b, names=True):
    np.testing.assert_allclose(a.x0, b.x0, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(a.v0, b.v0)
    np.testing.assert_array_equal(a.bonds, b.bonds)
    np.testing.assert_allclose(a.bond_rest, b.bond_rest, rtol=0, atol=1e-12)
    for key in ("bond_law", "damping", "group", "group_index", "rule", "self_gap", "pairs", "fixed"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert [(c.start, c.stop) for c in a.components] == [(c.start, c.stop) for c in b.components]
    assert [act.atoms.tolist() for act in a.actuators] == [act.atoms.tolist() for act in b.actuators]
    if names:
        assert [c.name for c in a.components] == [c.name for c in b.components]
        assert [act.name for act in a.actuators] == [act.name for act in b.actuators]


def rows(x):
    return "[" + ", ".join(f"[{float(p[0])!r}, {float(p[1])!r}, {float(p[2])!r}]" for p in x) + "]"


# --------------------------------------------------------------------------- rotation
def test_rpy_is_urdf_rz_ry_rx():
    np.testing.assert_allclose(rpy_matrix(*RPY), hand_rpy(*RPY), rtol=0, atol=1e-15)
    np.testing.assert_allclose(rpy_matrix(0, 0, math.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)  # yaw: x -> y
    np.testing.assert_allclose(rpy_matrix(math.pi / 2, 0, 0) @ [0, 1, 0], [0, 0, 1], atol=1e-15)  # roll: y -> z
    np.testing.assert_allclose(rpy_matrix(0, math.pi / 2, 0) @ [0, 0, 1], [1, 0, 0], atol=1e-15)  # pitch: z -> x


def test_pose_rotates_about_local_origin_then_translates(tmp_path):
    posed = write(tmp_path / "posed.yaml", f"""
        components:
          - name: s
            string: {{count: 4, start: [1, 0, 0], step: [2, 0.5, 0]}}
            pose: {{position: [3, -2, 7], rpy: {RPY}}}
            velocity: [1, 2, 3]
            bonds: {{nearest: 2}}
    """)
    local = np.array([1, 0, 0]) + np.arange(4)[:, None] * np.array([2, 0.5, 0])
    x = local @ hand_rpy(*RPY).T + np.array([3, -2, 7])
    plain = write(tmp_path / "plain.yaml", f"""
        components:
          - name: s
            positions: {rows(x)}
            velocity: [1, 2, 3]
            bonds: {{nearest: 2}}
    """)
    same_model(load_scene(posed), load_scene(plain))
    np.testing.assert_array_equal(load_scene(posed).v0, np.tile([1.0, 2, 3], (4, 1)))  # world frame


# --------------------------------------------------------------------------- shapes
def test_box_shape_is_the_centred_block(tmp_path):
    shaped = write(tmp_path / "a.yaml", """
        components:
          - {name: b, shape: {box: {size: [4, 2, 6]}, spacing: 2.0}, bonds: {within: 2.1}}
    """)
    block = write(tmp_path / "b.yaml", """
        components:
          - {name: b, block: {counts: [3, 2, 4], start: [-2, -1, -3], spacing: 2.0}, bonds: {within: 2.1}}
    """)
    same_model(load_scene(shaped), load_scene(block))


@pytest.mark.parametrize("shape, inside", [
    ("{sphere: {radius: 3.5}, spacing: 1.5}", lambda p: (p ** 2).sum(axis=1) <= 3.5 ** 2),
    ("{cylinder: {radius: 2.5, length: 5}, spacing: 1.0}",
     lambda p: ((p[:, :2] ** 2).sum(axis=1) <= 2.5 ** 2) & (np.abs(p[:, 2]) <= 2.5)),
])
def test_sphere_and_cylinder_keep_the_lattice_points_inside(tmp_path, shape, inside):
    shaped = write(tmp_path / "a.yaml", f"""
        components:
          - {{name: s, shape: {shape}, bonds: {{within: 1.6}}, pose: {{position: [1, 2, 3], rpy: {RPY}}}}}
    """)
    m = load_scene(shaped)
    spacing = 1.5 if "sphere" in shape else 1.0
    half = np.array([3.5, 3.5, 3.5]) if "sphere" in shape else np.array([2.5, 2.5, 2.5])
    axes = [(np.arange(n) - (n - 1) / 2) * spacing for n in (np.floor(2 * half / spacing).astype(int) + 1)]
    z, y, x = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    grid = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)  # x fastest, then y, then z
    local = grid[inside(grid)]
    placed = local @ hand_rpy(*RPY).T + np.array([1, 2, 3])
    plain = write(tmp_path / "b.yaml", f"""
        components:
          - {{name: s, positions: {rows(placed)}, bonds: {{within: 1.6}}}}
    """)
    same_model(m, load_scene(plain))
    assert m.n_atoms > 50


def test_nearest_bonds_refused_on_a_shape(tmp_path):
    f = write(tmp_path / "a.yaml", "components: [{name: s, shape: {sphere: {radius: 3}}, bonds: {nearest: 1}}]\n")
    with pytest.raises(SceneError, match=r"a\.yaml: components\[0\]\(s\)\.bonds\.nearest"):
        load_scene(f)


# --------------------------------------------------------------------------- meshes
trimesh = pytest.importorskip("trimesh")


def test_box_mesh_fills_as_the_box_shape(tmp_path):
    trimesh.creation.box(extents=[10, 6, 4]).export(tmp_path / "box.stl")  # faces' diagonals cross columns
    meshed = write(tmp_path / "a.yaml", "components: [{name: m, mesh: {file: box.stl, spacing: 2.0}}]\n")
    shaped = write(tmp_path / "b.yaml", "components: [{name: m, shape: {box: {size: [10, 6, 4]}}}]\n")
    same_model(load_scene(meshed), load_scene(shaped))
    assert load_scene(meshed).n_atoms == 6 * 4 * 3


def test_mesh_keeps_its_own_frame_and_scale(tmp_path):
    mesh = trimesh.creation.box(extents=[5, 3, 2])
    mesh.apply_transform(rpy_4x4(0, 0, 0.6, [10, 0, 1]))  # a rotated box away from the origin
    mesh.export(tmp_path / "part.obj")
    m = load_scene(write(tmp_path / "a.yaml", """
        components: [{name: m, mesh: {file: part.obj, spacing: 0.5, scale: 2.0}}]
    """))
    box = trimesh.creation.box(extents=[5, 3, 2])
    box.apply_transform(rpy_4x4(0, 0, 0.6, [10, 0, 1]))
    box.apply_scale(2.0)
    lo, hi = box.bounds
    axes = [lo[d] + hi[d] for d in range(3)]
    local = (m.x0 / 2.0 - [10, 0, 1]) @ hand_rpy(0, 0, 0.6)  # back into the unscaled box's own axes
    assert (np.abs(local) <= np.array([2.5, 1.5, 1.0]) + 1e-9).all()  # every atom inside
    assert abs(m.n_atoms - 2 ** 3 * 5 * 3 * 2 / 0.5 ** 3) / m.n_atoms < 0.15  # fills the volume
    np.testing.assert_allclose((m.x0.min(axis=0) + m.x0.max(axis=0)) / 2, np.array(axes) / 2, atol=0.5)


def rpy_4x4(r, p, y, t):
    out = np.eye(4)
    out[:3, :3] = hand_rpy(r, p, y)
    out[:3, 3] = t
    return out


def test_packaged_pebble_mesh_loads(tmp_path):
    from atom_previz.engine.resources import packaged_file

    pebble = packaged_file("meshes/pebble.stl")
    assert pebble is not None
    m = load_scene(write(tmp_path / "a.yaml", f"components: [{{name: p, mesh: {{file: '{pebble}'}}}}]\n"))
    assert ((m.x0 / [5, 4, 3]) ** 2).sum(axis=1).max() <= 1.0 + 1e-9
    assert m.n_atoms > 10


# --------------------------------------------------------------------------- use
FINGER = """
    components:
      - name: base
        block: {counts: [1, 1, 3], start: [0, 0, 0], spacing: 2.0}
        bonds: {within: 2.1}
        self_collision: all
      - name: tip
        string: {count: 2, start: [0, 0, 6], step: [0, 0, 2]}
        pose: {rpy: [0, 0.5, 0]}
        bonds: {nearest: 1}
        actuators: {push: [-1]}
    links: [[base, -1, tip, 0]]
    collide: none
    actuators: {pull: [base, all]}
"""


def test_use_equals_the_parts_written_out(tmp_path):
    write(tmp_path / "finger.yaml", FINGER)
    write(tmp_path / "gripper.yaml", f"""
        components:
          - {{name: left, use: finger.yaml, pose: {{position: [-3, 0, 0]}}}}
          - {{name: right, use: finger.yaml, pose: {{position: [3, 0, 0], rpy: [0, 0, {math.pi}]}}}}
    """)
    used = write(tmp_path / "scene.yaml", f"""
        components:
          - {{name: gripper, use: gripper.yaml, pose: {{position: [0, 0, 10], rpy: {RPY}}}, velocity: [0, 0, -1],
              damping: 0.2}}
          - {{name: ball, string: {{count: 2, start: [0, 0, -5], step: [2, 0, 0]}}}}
        collide: [[gripper, ball]]
        links: [[gripper, 0, ball, -1]]
    """)
    outer = hand_rpy(*RPY)
    tip_local = (np.array([[0, 0, 6], [0, 0, 8]]) @ hand_rpy(0, 0.5, 0).T)
    base_local = np.array([[0, 0, 0], [0, 0, 2], [0, 0, 4.0]])
    comps = []
    for side, t, rz in (("left", [-3, 0, 0], np.eye(3)), ("right", [3, 0, 0], hand_rpy(0, 0, math.pi))):
        for child, local, extra in (("base", base_local, "bonds: {within: 2.1}, self_collision: all,"
                                     " actuators: {pull: all}"),
                                    ("tip", tip_local, "bonds: {nearest: 1}, actuators: {push: [-1]}")):
            x = (local @ rz.T + t) @ outer.T + [0, 0, 10]
            comps.append(f"  - {{name: {side}_{child}, positions: {rows(x)}, velocity: [0, 0, -1], damping: 0.2,"
                         f" {extra}}}")
    plain = write(tmp_path / "plain.yaml", "components:\n" + "\n".join(comps) + """
  - {name: ball, string: {count: 2, start: [0, 0, -5], step: [2, 0, 0]}}
collide: [[left_base, ball], [left_tip, ball], [right_base, ball], [right_tip, ball], [left_base, right_base],
          [left_base, right_tip], [left_tip, right_base], [left_tip, right_tip]]
links: [[left_base, 0, ball, -1], [left_base, -1, left_tip, 0], [right_base, -1, right_tip, 0]]
""")
    a, b = load_scene(used), load_scene(plain)
    # actuators: the children's own first, then the part file's, in each leaf's order
    same_model(a, b, names=False)
    assert [c.name for c in a.components] == ["gripper/left/base", "gripper/left/tip", "gripper/right/base",
                                              "gripper/right/tip", "ball"]
    assert sorted(act.name for act in a.actuators) == ["gripper/left/base/pull", "gripper/left/tip/push",
                                                       "gripper/right/base/pull", "gripper/right/tip/push"]


def test_use_values_replace_the_childrens_own_and_the_outer_use_wins(tmp_path):
    """docs/scenes.md: velocity, damping and fixed on a use replace each child's own; an outer use wins over
    an inner one, however deep."""
    write(tmp_path / "inner.yaml", """
        components:
          - {name: c, block: {counts: [2, 1, 1], start: [0, 0, 0], spacing: 2}, damping: 0.01,
             velocity: [1, 0, 0]}
          - {name: d, positions: [[0, 6, 0]], damping: 0.02}
    """)
    write(tmp_path / "middle.yaml", """
        components: [{name: i, use: inner.yaml, damping: 0.2, velocity: [0, 2, 0]}]
    """)
    cases = {"": (0.2, [0, 2, 0]), ", damping: 0.5": (0.5, [0, 2, 0]),
             ", velocity: [0, 0, 3]": (0.2, [0, 0, 3]), ", damping: 0.5, velocity: [0, 0, 3]": (0.5, [0, 0, 3])}
    for extra, (damping, velocity) in cases.items():
        m = load_scene(write(tmp_path / "scene.yaml", f"components: [{{name: m, use: middle.yaml{extra}}}]\n"))
        assert m.damping.tolist() == [damping] * 3, extra
        assert m.v0.tolist() == [velocity] * 3, extra
    own = load_scene(write(tmp_path / "own.yaml", "components: [{name: m, use: inner.yaml}]\n"))
    assert own.damping.tolist() == [0.01, 0.01, 0.02] and own.v0.tolist() == [[1, 0, 0]] * 2 + [[0, 0, 0]]


def test_fixed_on_a_nested_use_fixes_every_child_and_they_never_move(tmp_path):
    write(tmp_path / "inner.yaml", """
        components:
          - {name: c, block: {counts: [2, 2, 1], start: [0, 0, 0], spacing: 2}, bonds: {within: 3}}
    """)
    write(tmp_path / "middle.yaml", "components: [{name: i, use: inner.yaml, fixed: true}]\n")
    m = load_scene(write(tmp_path / "scene.yaml", """
        gravity: [0, 0, -9.81]
        components:
          - {name: m, use: middle.yaml}
          - {name: free, positions: [[20, 0, 0]]}
    """))
    assert m.fixed.tolist() == [True] * 4 + [False]
    w = World(m)
    w.step(50)
    np.testing.assert_array_equal(w.state.x[:4], m.x0[:4])
    assert w.state.x[4, 2] < -0.1  # the free atom fell
    outer = load_scene(write(tmp_path / "outer.yaml", "components: [{name: m, use: inner.yaml, fixed: true}]\n"))
    assert outer.fixed.all()


def test_scene_text_resolves_parts_and_meshes_against_base(tmp_path, monkeypatch):
    """load_scene_text(text, source, base): the scene's own `use:` and mesh names are relative to base, as
    its `{file:}` arrays are; a part's names stay relative to the part file."""
    from atom_previz.engine import load_scene_text

    sub = tmp_path / "parts"
    sub.mkdir()
    trimesh.creation.box(extents=[4, 4, 4]).export(sub / "box.stl")
    write(sub / "finger.yaml", FINGER)
    write(sub / "boxed.yaml", "components: [{name: m, mesh: {file: box.stl, spacing: 2.0}}]\n")
    text = textwrap.dedent("""
        components:
          - {name: f, use: finger.yaml}
          - {name: b, use: boxed.yaml, pose: {position: [20, 0, 0]}}
          - {name: m, mesh: {file: box.stl, spacing: 2.0}, pose: {position: [-20, 0, 0]}}
    """)
    monkeypatch.chdir(tmp_path)  # neither name is beside the working folder or the source
    m = load_scene_text(text, "elsewhere/scene.yaml", base=sub)
    on_disk = load_scene(write(sub / "scene.yaml", text))
    same_model(m, on_disk, names=False)
    with pytest.raises(SceneError, match=f"no such part file '{sub / 'missing.yaml'}'"):
        load_scene_text(text.replace("finger.yaml", "missing.yaml"), "scene.yaml", base=sub)


def test_group_names_reach_inside(tmp_path):
    write(tmp_path / "finger.yaml", FINGER)
    m = load_scene(write(tmp_path / "scene.yaml", """
        components:
          - {name: g, use: finger.yaml}
          - {name: ball, positions: [[10, 0, 0]]}
        collide: [[g/tip, ball]]
    """))
    names = [c.name for c in m.components]
    assert m.rule[names.index("g/tip"), names.index("ball")] != 0
    assert m.rule[names.index("g/base"), names.index("ball")] == 0
    assert m.rule[names.index("g/base"), names.index("g/tip")] == 0  # the part's collide: none


def test_fixed_and_planes_reach_the_model_and_the_world(tmp_path):
    f = write(tmp_path / "scene.yaml", """
        components:
          - {name: floor, shape: {box: {size: [4, 4, 0]}}, fixed: true}
          - {name: ball, positions: [[0, 0, 3]], velocity: [0, 0, -1]}
        planes: [{name: ground, point: [0, 0, -1], normal: [0, 0, 5]}]
    """)
    m = load_scene(f)
    assert m.fixed.tolist() == [True] * 9 + [False]
    np.testing.assert_array_equal(m.plane_normal, [[0, 0, 1.0]])
    np.testing.assert_array_equal(m.plane_point, [[0, 0, -1.0]])
    assert m.plane_names == ("ground",)
    w = World(m)  # the engine steps them (test_fixed_planes.py)
    w.step(400)
    np.testing.assert_array_equal(w.state.x[:9], m.x0[:9])
    assert w.state.v[9, 2] > 0  # the ball bounced off the floor's centre atom
    old = load_scene("paper_4_2_string_2bonds")
    assert not old.fixed.any() and old.plane_point.shape == (0, 3)


def test_run_steps_a_plane_scene(tmp_path):
    """A ball falls onto the plane and bounces: run reaches the plane within its steps, and the ball ends above it
    moving up, after its centre came within 1 of the plane (the contact pushed it)."""
    f = write(tmp_path / "scene.yaml", """
        gravity: [0, 0, -9.81]
        components: [{name: ball, positions: [[0, 0, 3]]}]
        planes: [{name: ground, point: [0, 0, 0], normal: [0, 0, 1]}]
    """)
    r = subprocess.run([sys.executable, "-m", "atom_previz", "run", str(f), "--steps", "100", "--json"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    import json

    out = json.loads(r.stdout)
    z, vz = out["positions"][0][2], out["velocities"][0][2]
    assert 0 < z < 3 and vz > 0 and out["slips"]["count"] == 0  # bounced back off the plane


# --------------------------------------------------------------------------- bad input
def cycle(tmp):
    write(tmp / "a.yaml", "components: [{name: b, use: b.yaml}]\n")
    write(tmp / "b.yaml", "components: [{name: a, use: a.yaml}]\n")
    return "components: [{name: x, use: a.yaml}]", (r"b\.yaml: components\[0\]\(x/b/a\)\.use: use cycle: "
                                                      r".*scene\.yaml -> .*a\.yaml -> .*b\.yaml -> .*a\.yaml$")


def deep(tmp):
    for d in range(MAX_DEPTH + 1):
        write(tmp / f"p{d}.yaml", f"components: [{{name: c, use: p{d + 1}.yaml}}]\n")
    write(tmp / f"p{MAX_DEPTH + 1}.yaml", "components: [{name: c, positions: [[0, 0, 0]]}]\n")
    return "components: [{name: x, use: p1.yaml}]", r"p8\.yaml: components\[0\]\(.*\)\.use: parts nest deeper than 8"


def open_mesh(tmp):
    box = trimesh.creation.box(extents=[4, 4, 4])
    box.update_faces(np.arange(len(box.faces)) != 0)
    box.export(tmp / "open.stl")
    return "components: [{name: m, mesh: {file: open.stl}}]", r"components\[0\]\(m\)\.mesh\.file: .*not a closed"


def bad_mesh(tmp):
    (tmp / "junk.stl").write_bytes(b"\x00garbage")
    return "components: [{name: m, mesh: {file: junk.stl}}]", r"components\[0\]\(m\)\.mesh\.file: "


def planes_in_part(tmp):
    write(tmp / "p.yaml", "components: [{name: a, positions: [[0, 0, 0]]}]\nplanes: []\n")
    return "components: [{name: x, use: p.yaml}]", r"p\.yaml: planes: planes belong to the scene"


def unknown_part_key(tmp):
    write(tmp / "p.yaml", "components: [{name: a, positions: [[0, 0, 0]]}]\ngravity: [0, 0, 1]\n")
    return "components: [{name: x, use: p.yaml}]", r"p\.yaml: gravity: unknown key"


def duplicate_actuator(tmp):
    write(tmp / "p.yaml", "components: [{name: a, positions: [[0, 0, 0]], actuators: {f: all}}]\n"
                          "actuators: {f: [a, all]}\n")
    return "components: [{name: x, use: p.yaml}]", r"p\.yaml: actuators\.f: two actuators are named 'x/a/f'"


BAD = {
    "cycle": cycle,
    "depth": deep,
    "missing part": lambda t: ("components: [{name: x, use: nope.yaml}]",
                               r"scene\.yaml: components\[0\]\(x\)\.use: no such part file .*nope\.yaml"),
    "missing mesh": lambda t: ("components: [{name: m, mesh: {file: nope.stl}}]",
                               r"components\[0\]\(m\)\.mesh\.file: no such mesh file"),
    "open mesh": open_mesh,
    "unreadable mesh": bad_mesh,
    "too small": lambda t: ("components: [{name: s, shape: {sphere: {radius: 1.0}, spacing: 2.0}}]",
                            r"components\[0\]\(s\)\.shape: too small to hold one lattice point at spacing 2"),
    "spacing 0": lambda t: ("components: [{name: s, shape: {box: {size: [2, 2, 2]}, spacing: 0}}]",
                            r"components\[0\]\(s\)\.shape\.spacing: must be > 0"),
    "spacing < 0 mesh": lambda t: ("components: [{name: s, mesh: {file: a.stl, spacing: -1}}]",
                                   r"components\[0\]\(s\)\.mesh\.spacing: must be > 0"),
    "rpy nan": lambda t: ("components: [{name: s, positions: [[0, 0, 0]], pose: {rpy: [0, .nan, 0]}}]",
                          r"components\[0\]\(s\)\.pose\.rpy\[1\]: must be finite"),
    "position inf": lambda t: ("components: [{name: s, positions: [[0, 0, 0]], pose: {position: [.inf, 0, 0]}}]",
                               r"components\[0\]\(s\)\.pose\.position\[0\]: must be finite"),
    "zero normal": lambda t: ("components: [{name: s, positions: [[0, 0, 0]]}]\n"
                              "planes: [{name: f, point: [0, 0, 0], normal: [0, 0, 0]}]",
                              r"planes\[0\]\.normal: must have a non-zero finite length"),
    "slash in name": lambda t: ("components: [{name: a/b, positions: [[0, 0, 0]]}]",
                                r"components\[0\]\.name: component names may not contain '/'"),
    "slash in plane": lambda t: ("components: [{name: a, positions: [[0, 0, 0]]}]\n"
                                 "planes: [{name: a/b, point: [0, 0, 0], normal: [0, 0, 1]}]",
                                 r"planes\[0\]\.name: plane names may not contain '/'"),
    "duplicate names": lambda t: ("components: [{name: a, positions: [[0, 0, 0]], fixed: true},"
                                  " {name: a, positions: [[5, 0, 0]]}]",
                                  r"components\[1\]\.name: component names must be unique"),
    "duplicate after prefixing": duplicate_actuator,
    "planes in a part": planes_in_part,
    "other part key": unknown_part_key,
    "too many atoms": lambda t: ("components: [{name: s, shape: {box: {size: [100000.0, 100000.0, 100000.0]}}}]",
                                 r"components\[0\]\(s\)\.shape: .*over the atom limit"),
    "velocity on fixed": lambda t: ("components: [{name: s, positions: [[0, 0, 0]], fixed: true, velocity: [1, 0, 0]}]",
                                    r"components\[0\]\(s\)\.velocity: a fixed component never moves"),
    "velocity on a fixed use": lambda t: (write(t / "p.yaml", "components: [{name: a, positions: [[0, 0, 0]]}]\n")
                                          and "components: [{name: x, use: p.yaml, fixed: true, velocity: [1, 0, 0]}]",
                                          r"components\[0\]\(x\)\.velocity: a fixed component never moves"),
    "unknown use key": lambda t: (write(t / "p.yaml", "components: [{name: a, positions: [[0, 0, 0]]}]\n")
                                  and "components: [{name: x, use: p.yaml, bonds: rigid}]",
                                  r"components\[0\]\(x\)\.bonds: unknown key"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_one_line_naming_file_and_key(tmp_path, case):
    text, pattern = BAD[case](tmp_path)
    f = write(tmp_path / "scene.yaml", text + "\n")
    with pytest.raises(SceneError) as e:
        load_scene(f)
    msg = str(e.value)
    assert "\n" not in msg
    assert __import__("re").search(pattern, msg), msg


def test_bad_part_exits_2_from_the_cli(tmp_path):
    f = write(tmp_path / "scene.yaml", "components: [{name: x, use: nope.yaml}]\n")
    r = subprocess.run([sys.executable, "-m", "atom_previz", "run", str(f)], capture_output=True, text=True)
    assert r.returncode == 2 and "no such part file" in r.stderr and "Traceback" not in r.stderr


def test_a_bad_velocity_or_damping_on_a_use_is_named_where_it_is_written():
    """Found by the scene fuzz test: `velocity: null` on a `use:` component was reported in the part file."""
    from pathlib import Path

    from atom_previz.engine import SceneError, load_scene_text

    scene = str(Path(__file__).resolve().parent.parent / "config" / "scenes" / "x.yaml")
    for key in ("velocity", "damping"):
        text = f"components:\n- name: gripper\n  use: ../parts/gripper.yaml\n  {key}: null\n"
        with pytest.raises(SceneError) as e:
            load_scene_text(text, scene)
        assert str(e.value).startswith(f"{scene}: components[0](gripper).{key}: must be"), str(e.value)
