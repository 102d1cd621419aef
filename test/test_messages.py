"""Message builders (atom_previz.ros.messages): no node, no DDS."""
import numpy as np
import pytest

pytest.importorskip("rclpy")

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import PointCloud2, PointField  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from atom_previz.engine import World, build_model, load_scene  # noqa: E402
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
