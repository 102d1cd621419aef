"""Message builders (atom_previz.ros.messages): no node, no DDS."""
import numpy as np
import pytest

pytest.importorskip("rclpy")

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import PointCloud2, PointField  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from atom_previz.engine import World, build_model, load_scene  # noqa: E402
from atom_previz.record import palette  # noqa: E402
from atom_previz.ros import messages as M  # noqa: E402


@pytest.fixture(scope="module")
def world():
    w = World(load_scene("paper_4_6_nonrigid_strings"))
    w.step(7)
    return w


def test_markers_one_sphere_list_per_component(world):
    ma = M.marker_array(world.model, world.state, world.state.time, frame_id="map")
    assert [m.ns for m in ma.markers] == ["left", "right"]
    colors = set()
    for i, (m, c) in enumerate(zip(ma.markers, world.model.components)):
        assert m.type == Marker.SPHERE_LIST and m.action == Marker.ADD and m.id == i
        assert (m.scale.x, m.scale.y, m.scale.z) == (2.0, 2.0, 2.0)
        assert m.pose.orientation.w == 1.0 and m.color.a == 1.0
        assert m.header.frame_id == "map"
        assert M.to_seconds(m.header.stamp) == pytest.approx(world.state.time)
        pts = np.array([[p.x, p.y, p.z] for p in m.points])
        np.testing.assert_array_equal(pts, world.state.x[c.start:c.stop])
        colors.add((m.color.r, m.color.g, m.color.b))
    assert len(colors) == 2


def test_markers_cdr_round_trips_and_bonds(world):
    data = M.marker_array_cdr(world.model, world.state, 3.5, bonds=True)
    ma = deserialize_message(data, MarkerArray)
    assert deserialize_message(serialize_message(ma), MarkerArray) == ma
    bonds = ma.markers[-1]
    assert bonds.ns == M.BONDS_NS and bonds.type == Marker.LINE_LIST
    pts = np.array([[p.x, p.y, p.z] for p in bonds.points])
    np.testing.assert_array_equal(pts, world.state.x[world.model.bonds.reshape(-1)])
    # the template is reused: a later state gives later points
    w2 = World(world.model)
    ma0 = M.marker_array(w2.model, w2.state, 0.0)
    np.testing.assert_array_equal([ma0.markers[0].points[0].x], [w2.model.x0[0, 0]])


def test_cloud_fields_and_values(world):
    pc = M.point_cloud(world.model, world.state, world.state.time)
    assert isinstance(pc, PointCloud2)
    assert (pc.height, pc.width, pc.point_step, pc.row_step) == (1, 140, 32, 32 * 140)
    assert not pc.is_bigendian and pc.is_dense and pc.header.frame_id == "world"
    got = [(f.name, f.offset, f.datatype, f.count) for f in pc.fields]
    f32, u32, u16 = PointField.FLOAT32, PointField.UINT32, PointField.UINT16
    assert got == [("x", 0, f32, 1), ("y", 4, f32, 1), ("z", 8, f32, 1), ("vx", 12, f32, 1),
                   ("vy", 16, f32, 1), ("vz", 20, f32, 1), ("atom", 24, u32, 1), ("component", 28, u16, 1)]
    a = M.cloud_array(pc)
    xyz = np.stack([a["x"], a["y"], a["z"]], axis=1)
    vel = np.stack([a["vx"], a["vy"], a["vz"]], axis=1)
    np.testing.assert_allclose(xyz, world.state.x, rtol=1e-6)
    np.testing.assert_allclose(vel, world.state.v, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(a["atom"], np.arange(140))
    np.testing.assert_array_equal(a["component"], [0] * 70 + [1] * 70)
    # cdr bytes decode to the same
    np.testing.assert_array_equal(M.cloud_array(M.point_cloud_cdr(world.model, world.state, 0.0)), a)


def test_cloud_explicit_form_is_one_component():
    w = World(load_scene("paper_4_1_bond"))
    a = M.cloud_array(M.point_cloud(w.model, w.state, 0.0))
    assert (a["component"] == 0).all() and a.shape[0] == w.model.n_atoms
    ma = M.marker_array(w.model, w.state, 0.0)
    assert [m.ns for m in ma.markers] == ["atoms"]


def test_block_scene_and_many_components():
    comps = [{"name": f"c{i}", "block": {"counts": [3, 2, 2], "start": [20.0 * i, 0, 0], "spacing": 2.0}}
             for i in range(12)]
    m = build_model({"components": comps, "collide": "none"})
    w = World(m)
    ma = M.marker_array(m, w.state, 0.0)
    assert len(ma.markers) == 12 and all(len(k.points) == 12 for k in ma.markers)
    assert len({(k.color.r, k.color.g, k.color.b) for k in ma.markers}) == 12
    a = M.cloud_array(M.point_cloud(m, w.state, 0.0))
    np.testing.assert_array_equal(a["component"], np.repeat(np.arange(12), 12))


def test_clock_time_and_diagnostics(world):
    assert M.clock(2.25).clock.sec == 2 and M.clock(2.25).clock.nanosec == 250_000_000
    assert M.time_msg(0.1).nanosec == 100_000_000
    d = M.diagnostics(world, world.state.time, real_time_factor=0.5, accepted=3, rejected=2)
    st = d.status[0]
    values = {kv.key: kv.value for kv in st.values}
    assert values["step"] == "7" and values["commands_rejected"] == "2" and values["commands_accepted"] == "3"
    assert float(values["real_time_factor"]) == 0.5 and float(values["kinetic_energy"]) > 0
    assert values["momentum"].startswith("[") and "contacts" in values
    assert st.level == st.WARN  # rejections of unknown age count
    terms = world.energy_terms()
    assert float(values["energy"]) == pytest.approx(world.energy(), rel=1e-8)
    assert float(values["bond_energy"]) == pytest.approx(terms["bond"], rel=1e-8)
    why = "/atom_previz/wrench: wrench.force.x is nan; every value must be finite"
    st = M.diagnostics(world, 0.0, rejected=2, last_rejection=why, since_rejection=1.0).status[0]
    assert st.level == st.WARN and st.message == f"2 command(s) rejected, the last: {why}"
    st = M.diagnostics(world, 0.0, rejected=2, last_rejection=why, since_rejection=M.REJECTION_QUIET).status[0]
    assert st.level == st.OK and {kv.key: kv.value for kv in st.values}["last_rejection"] == why


def test_diagnostics_from_world_values_of_a_snapshot():
    """world_values reads only its arguments: values taken from a snapshot give the message the world gave
    then, key for key and in the same order, however far the world has stepped since."""
    world = World(load_scene("paper_4_6_nonrigid_strings"))
    world.step(7)
    snapshot = world.state.copy()
    values = M.world_values(world.model, snapshot, world.neighbor_pairs(), world.contacts(), world.integrator,
                            world.dt)
    then = M.diagnostics(world, snapshot.time, real_time_factor=0.5, accepted=3)
    world.step(5)
    later = M.diagnostics(world, snapshot.time, real_time_factor=0.5, accepted=3, values=values)
    assert [(kv.key, kv.value) for kv in later.status[0].values] == [(kv.key, kv.value)
                                                                     for kv in then.status[0].values]
    assert [kv.key for kv in then.status[0].values][:5] == ["step", "sim_time", "real_time_factor",
                                                            "target_real_time_factor", "energy"]


def test_builders_are_thread_safe_and_templates_per_model():
    from concurrent.futures import ThreadPoolExecutor

    m = build_model({"components": [{"name": "b", "block": {"counts": [20, 20, 10], "start": [0, 0, 0],
                                                           "spacing": 2.0}}], "collide": "none"})
    states = []
    for k in range(4):
        w = World(m)
        w.state.x[:] += k
        states.append(w.state)

    def build(k):
        return k, M.cloud_array(M.point_cloud_cdr(m, states[k], float(k)))

    with ThreadPoolExecutor(4) as ex:
        for k, a in ex.map(build, [0, 1, 2, 3] * 5):
            np.testing.assert_allclose(a["x"], states[k].x[:, 0], rtol=1e-6)
    # many models: the template cache evicts, every model still gets its own layout
    for n in range(1, 25):
        mn = build_model({"components": [{"name": "s", "string": {"count": n, "start": [0, 0, 0],
                                                                   "step": [2.5, 0, 0]}}]})
        wn = World(mn)
        assert M.point_cloud(mn, wn.state, 0.0).width == n
        assert len(M.marker_array(mn, wn.state, 0.0).markers[0].points) == n


PART = """
components:
  - {name: base, block: {counts: [1, 1, 3], start: [0, 0, 0], spacing: 2.0}, bonds: {within: 2.1}}
  - {name: tip, string: {count: 2, start: [0, 0, 6], step: [0, 0, 2]}, bonds: {nearest: 1}}
links: [[base, -1, tip, 0]]
"""


@pytest.fixture(scope="module")
def gripper(tmp_path_factory):
    """Two uses of a part (names NAME/child), a fixed floor, a tilted plane: no World needed for messages."""
    from atom_previz.engine import load_scene

    d = tmp_path_factory.mktemp("parts")
    (d / "finger.yaml").write_text(PART)
    (d / "scene.yaml").write_text("""
components:
  - {name: left, use: finger.yaml, pose: {position: [-3, 0, 2]}}
  - {name: right, use: finger.yaml, pose: {position: [3, 0, 2], rpy: [0, 0, 3.141592653589793]}}
  - {name: floor, block: {counts: [4, 4, 1], start: [-3, -3, -2], spacing: 2.0}, fixed: true}
planes:
  - {name: ground, point: [0, 0, -3], normal: [0, 0, 1]}
  - {name: ramp, point: [20, 0, 0], normal: [-1, 0, 1]}
""")
    return load_scene(str(d / "scene.yaml"))


def rotate(q, v):
    """v rotated by the unit quaternion q = (x, y, z, w)."""
    u, w = np.asarray(q[:3]), q[3]
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def test_markers_name_colour_and_grey_every_component_and_draw_the_planes(gripper):
    from types import SimpleNamespace

    m = gripper
    ma = M.marker_array(m, SimpleNamespace(x=m.x0), 1.5, bonds=True)
    names = [c.name for c in m.components]
    assert names == ["left/base", "left/tip", "right/base", "right/tip", "floor"]
    spheres = [k for k in ma.markers if k.type == Marker.SPHERE_LIST]
    assert [k.ns for k in spheres] == names and [k.id for k in spheres] == list(range(5))
    rgb = np.array([[k.color.r, k.color.g, k.color.b] for k in spheres])
    assert len({tuple(c) for c in rgb}) == 5  # a distinct colour each, fixed ones included
    np.testing.assert_allclose(rgb, palette.marker_colors(m), atol=1e-7)  # the same in every run: from the index
    np.testing.assert_allclose(rgb[:4], palette.component_colors(5)[:4], atol=1e-7)
    # the fixed floor is greyed: its colour mixed into grey, far less saturated than the moving ones
    spread = rgb.max(axis=1) - rgb.min(axis=1)
    assert spread[4] < 0.5 * spread[:4].min()
    # one thin CUBE per plane, after the components, before the bonds
    planes = [k for k in ma.markers if k.ns == M.PLANES_NS]
    assert [k.type for k in planes] == [Marker.CUBE] * 2 and [k.id for k in planes] == [0, 1]
    assert [k.text for k in planes] == ["ground", "ramp"] and ma.markers[-1].ns == M.BONDS_NS
    assert [k.ns for k in ma.markers] == names + [M.PLANES_NS] * 2 + [M.BONDS_NS]
    reach = np.ptp(m.x0, axis=0).max()
    for k, point, normal in zip(planes, m.plane_point, m.plane_normal):
        q = [k.pose.orientation.x, k.pose.orientation.y, k.pose.orientation.z, k.pose.orientation.w]
        np.testing.assert_allclose(rotate(q, np.array([0.0, 0, 1])), normal, atol=1e-12)  # local z = normal
        c = np.array([k.pose.position.x, k.pose.position.y, k.pose.position.z])
        assert (c - point) @ normal == pytest.approx(-0.5 * k.scale.z, abs=1e-12)  # top face on the plane
        assert k.scale.z <= 0.2 and k.scale.x == k.scale.y > reach  # thin and larger than the scene
        assert k.header.frame_id == "world" and M.to_seconds(k.header.stamp) == 1.5 and 0 < k.color.a < 1
    assert not [k for k in M.marker_array(load_scene("paper_4_1_bond"), SimpleNamespace(
        x=load_scene("paper_4_1_bond").x0), 0.0).markers if k.ns == M.PLANES_NS]  # no planes, no cubes


def test_pose_array_one_pose_per_component(gripper):
    from types import SimpleNamespace

    from geometry_msgs.msg import PoseArray

    from atom_previz.engine.poses import component_poses

    m = gripper
    x = m.x0.copy()
    c = m.component("right/base")
    turn = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # a quarter turn about x (the base is a line along z)
    x[c.start:c.stop] = (x[c.start:c.stop] - x[c.start:c.stop].mean(0)) @ turn.T + [7.0, 8.0, 9.0]
    data = M.pose_array_cdr(m, SimpleNamespace(x=x), 2.25, frame_id="map")
    msg = M.pose_array(m, SimpleNamespace(x=x), 2.25, frame_id="map")
    assert isinstance(msg, PoseArray) and deserialize_message(serialize_message(msg), PoseArray) == msg
    assert msg.header.frame_id == "map" and M.to_seconds(msg.header.stamp) == 2.25 and len(msg.poses) == 5
    p, q = M.pose_arrays(data)
    want = component_poses(m, x)
    np.testing.assert_array_equal(p, want.positions)
    np.testing.assert_array_equal(q, want.quaternions())
    k = [cc.name for cc in m.components].index("right/base")
    np.testing.assert_allclose(p[k], [7.0, 8.0, 9.0], atol=1e-12)
    np.testing.assert_allclose(q[k], [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-12)
    np.testing.assert_allclose(q[[i for i in range(5) if i != k]], [[0, 0, 0, 1.0]] * 4, atol=1e-12)
    np.testing.assert_array_equal(M.pose_arrays(msg)[1], q)
