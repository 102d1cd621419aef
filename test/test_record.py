"""Recording: rosbag2 layout, read back by mcap, rosbags and Foxglove's libraries; faults."""
import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from atom_previz.engine import World, load_scene  # noqa: E402
from atom_previz.record import schema  # noqa: E402
from atom_previz.record.reader import Bag, BagError, recover  # noqa: E402
from atom_previz.ros.recording import WorldRecorder, stamp_ns  # noqa: E402
from atom_previz.record.writer import Recorder  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NS = "/atom_previz"
TOPICS = [f"{NS}/markers", f"{NS}/cloud", "/clock", "/diagnostics", f"{NS}/wrench", f"{NS}/actuators", f"{NS}/poses"]
STAMPED = {f"{NS}/cloud", "/diagnostics", f"{NS}/wrench", f"{NS}/poses"}


@pytest.fixture(scope="module")
def bag_dir(tmp_path_factory):
    """600 steps of the 4.6 scene at 30 Hz, with a wrench and an actuator command every 50 steps."""
    d = tmp_path_factory.mktemp("bags") / "strings"
    w = World(load_scene("paper_4_6_nonrigid_strings"))
    rec = WorldRecorder(w, d, rate=30.0)
    assert rec.ok, rec.error
    rec.record_state()
    while w.state.step < 600:
        if w.state.step % 50 == 0:
            ws = WrenchStamped()
            ws.header.frame_id = "left"
            ws.header.stamp.sec, ws.header.stamp.nanosec = divmod(stamp_ns(w.state.time), 1_000_000_000)
            ws.wrench.force.x = 1.0
            rec.record_command("wrench", ws)
            rec.record_command("actuators", Float64MultiArray(data=[0.0, 0.0, 1.0]))
        w.step(min(600 - w.state.step, rec.steps_until_due(), 50 - w.state.step % 50))
        rec.maybe_record_state()
    if rec.last_step != w.state.step:
        rec.record_state()
    assert rec.close() is not None
    return d


def test_bag_directory_layout_and_metadata_yaml(bag_dir):
    assert sorted(p.name for p in bag_dir.iterdir()) == ["metadata.yaml", "strings_0.mcap"]
    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["strings_0.mcap"]
    assert info["files"][0]["path"] == "strings_0.mcap"
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert sorted(counts) == sorted(TOPICS)
    assert counts["/clock"] == 181  # t = 0, 1/30, ..., 6.0
    assert counts[f"{NS}/wrench"] == counts[f"{NS}/actuators"] == 12
    assert sum(counts.values()) == info["message_count"] == info["files"][0]["message_count"]
    assert info["starting_time"]["nanoseconds_since_epoch"] == 0
    assert info["duration"]["nanoseconds"] == stamp_ns(6.0)
    for t in info["topics_with_message_count"]:
        md = t["topic_metadata"]
        assert md["serialization_format"] == "cdr"
        assert md["type_description_hash"].startswith("RIHS01_")
        q = md["offered_qos_profiles"][0]
        latched = md["name"] in (f"{NS}/markers", f"{NS}/cloud", f"{NS}/poses")  # as the node offers them
        assert q["reliability"] == "reliable" and q["history"] == "unknown"
        assert q["durability"] == ("transient_local" if latched else "volatile")


def test_mcap_records_as_rosbag2_writes_them(bag_dir):
    with open(bag_dir / "strings_0.mcap", "rb") as f:  # the whole file, data section CRC included
        from mcap.stream_reader import StreamReader

        assert sum(1 for _ in StreamReader(f, validate_crcs=True).records) > 100
    with open(bag_dir / "strings_0.mcap", "rb") as f:
        r = make_reader(f, validate_crcs=True)
        assert r.get_header().profile == "ros2"
        s = r.get_summary()
        records = [(m.name, m.metadata) for m in r.iter_metadata()]
        metas = dict(records)  # the last of each name
        by_topic = {}
        for _sch, ch, msg in r.iter_messages():
            by_topic.setdefault(ch.topic, []).append(msg.log_time)
    assert s.statistics.message_count == sum(len(v) for v in by_topic.values())
    assert s.statistics.chunk_count == len(s.chunk_indexes) > 1
    assert all(ci.message_index_offsets for ci in s.chunk_indexes)  # message indexes per chunk
    for ch in s.channels.values():
        sch = s.schemas[ch.schema_id]
        assert ch.message_encoding == "cdr" and sch.encoding == "ros2msg"
        assert sch.data.decode() == schema.full_definition(sch.name)
        assert set(ch.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        assert ch.metadata["topic_type_hash"] == schema.type_hash(sch.name) != ""
        qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        assert qos[0]["reliability"] == "reliable" and qos[0]["deadline"] == schema.INFINITE
    # rosbag2 writes its metadata record on open (no topics yet) and again on close
    opening = [yaml.safe_load(m["serialized_metadata"]) for n, m in records if n == "rosbag2"]
    assert len(opening) == 2 and opening[0]["message_count"] == 0 and opening[0]["topics_with_message_count"] == []
    # the rosbag2 metadata record holds what metadata.yaml holds
    serialized = yaml.safe_load(metas["rosbag2"]["serialized_metadata"])
    on_disk = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert serialized == on_disk
    # and the bag explains itself: scene, dt, the scene text
    assert metas["atom_previz"]["scene"] == "paper_4_6_nonrigid_strings"
    assert float(metas["atom_previz"]["dt"]) == 0.01 and "components:" in metas["atom_previz"]["scene_text"]
    # chunks close at least every half second of simulation: a hard kill loses < 1 s
    assert max(ci.message_end_time - ci.message_start_time for ci in s.chunk_indexes) < 1_000_000_000


def test_definition_text_assembled_like_rosbag2():
    text = schema.full_definition("sensor_msgs/msg/PointCloud2")
    assert text.startswith(schema.msg_text("sensor_msgs/msg/PointCloud2"))
    lines = text.split("\n")
    heads = [lines[i + 1] for i, line in enumerate(lines) if line == "=" * 80]
    # depth first, dependencies in sorted order, each once (LocalMessageDefinitionSource)
    assert heads == ["MSG: sensor_msgs/PointField", "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    ma = schema.full_definition("visualization_msgs/msg/MarkerArray")
    heads = [h for h in ma.split("\n") if h.startswith("MSG: ")]
    assert heads[0] == "MSG: visualization_msgs/Marker" and len(heads) == len(set(heads))
    assert "MSG: std_msgs/Header" in heads and "MSG: geometry_msgs/Point" in heads


def test_rosbags_reads_every_message(bag_dir):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    want = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    seen = {}
    with Reader(bag_dir) as r:
        assert r.message_count == info["message_count"]
        assert {c.topic: c.msgcount for c in r.connections} == want
        for conn, t, raw in r.messages():
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            seen[conn.topic] = seen.get(conn.topic, 0) + 1
            if conn.topic in STAMPED:
                assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == t
            elif conn.topic == "/clock":
                assert msg.clock.sec * 10**9 + msg.clock.nanosec == t
            elif conn.topic == f"{NS}/markers":
                assert len(msg.markers) == 2 and all(
                    m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == t for m in msg.markers)
                assert sum(len(m.points) for m in msg.markers) == 140
            elif conn.topic == f"{NS}/poses":
                assert len(msg.poses) == 2 and msg.header.frame_id == "world"
    assert seen == {k: v for k, v in want.items() if v}


def test_log_times_follow_simulation_time(bag_dir):
    bag = Bag(bag_dir)
    clock = [t for _, _, t, _ in bag.raw_messages(["/clock"])]
    steps = np.rint(np.array(clock) / 1e7).astype(int)  # dt = 0.01
    assert steps[0] == 0 and steps[-1] == 600
    assert np.all(np.diff(steps) >= 3) and np.all(np.diff(steps) <= 4)  # 30 Hz of sim time, dt 0.01
    _, _, msg = next(iter(bag.messages([f"{NS}/cloud"])))
    from atom_previz.ros.messages import cloud_array

    a = cloud_array(msg)
    np.testing.assert_allclose(np.stack([a["x"], a["y"], a["z"]], 1),
                               load_scene("paper_4_6_nonrigid_strings").x0, atol=1e-6)


def test_poses_are_recorded_with_every_state(bag_dir):
    """~/poses in the bag: at every state, each component's pose is engine/poses.py's from that state's cloud
    (float32, so to 1e-5), at the cloud's log time."""
    from atom_previz.engine.poses import component_poses
    from atom_previz.ros.messages import cloud_array, pose_arrays

    bag = Bag(bag_dir)
    model = load_scene("paper_4_6_nonrigid_strings")
    clouds = {t: data for _, _, t, data in bag.raw_messages([f"{NS}/cloud"])}
    poses = list(bag.raw_messages([f"{NS}/poses"]))
    assert len(poses) == len(clouds) == bag.counts()["/clock"]
    bent = 0
    for _, type_name, t, data in poses:
        assert type_name == "geometry_msgs/msg/PoseArray"
        a = cloud_array(clouds[t])
        want = component_poses(model, np.stack([a["x"], a["y"], a["z"]], axis=1).astype(np.float64))
        p, q = pose_arrays(data)
        np.testing.assert_allclose(p, want.positions, atol=1e-5)
        np.testing.assert_allclose(q, want.quaternions(), atol=1e-5)
        bent += bool(np.any(np.abs(q[:, :3]) > 1e-3))
    assert bent  # the strings turn as they collide: not all identities


FOXGLOVE = ROOT / "test" / "foxglove"  # package.json + package-lock.json pin every npm package


def _foxglove_modules():
    """node_modules with @mcap/core, @foxglove/rosmsg, @foxglove/rosmsg2-serialization (npm ci, cached)."""
    cache = Path(os.environ.get("ATOM_PREVIZ_NPM_CACHE", Path.home() / ".cache" / "atom_previz" / "foxglove-npm"))
    mods = cache / "node_modules"
    lock = (FOXGLOVE / "package-lock.json").read_text()
    if (cache / "package-lock.json").is_file() and (cache / "package-lock.json").read_text() == lock \
            and (mods / "@mcap" / "core" / "package.json").is_file():
        return mods
    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.skip("Node.js/npm not installed")
    cache.mkdir(parents=True, exist_ok=True)
    for name in ("package.json", "package-lock.json"):
        shutil.copy(FOXGLOVE / name, cache / name)
    try:
        p = subprocess.run(["npm", "ci", "--no-audit", "--no-fund", "--prefix", str(cache)],
                           capture_output=True, text=True, timeout=180)
    except subprocess.TimeoutExpired:
        pytest.skip("npm registry unreachable (npm ci timed out)")
    if p.returncode != 0:
        if any(k in p.stderr for k in ("ENOTFOUND", "EAI_AGAIN", "ECONNREFUSED", "ETIMEDOUT", "ECONNRESET",
                                       "network")):
            pytest.skip(f"npm registry unreachable: {p.stderr.strip().splitlines()[-1]}")
        pytest.fail(f"npm ci failed: {p.stderr[-500:]}")
    return mods


def test_foxglove_libraries_decode_every_message(bag_dir):
    mods = _foxglove_modules()
    p = subprocess.run(["node", str(FOXGLOVE / "decode.cjs"), str(bag_dir / "strings_0.mcap")],
                       capture_output=True, text=True, timeout=60, env={**os.environ, "NODE_PATH": str(mods)})
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["errors"] == [] and out["profile"] == "ros2"
    counts = Bag(bag_dir).counts()
    assert {t: c["count"] for t, c in out["channels"].items()} == counts
    for topic, c in out["channels"].items():
        assert c["schemaEncoding"] == "ros2msg" and c["messageEncoding"] == "cdr"
        assert c["stampMismatches"] == 0, topic
    assert out["channels"][f"{NS}/cloud"]["first"]["width"] == 140
    assert out["channels"][f"{NS}/markers"]["first"]["markers"] == 2
    assert out["statistics"] == sum(counts.values())
    assert set(out["metadata"]) == {"rosbag2", "atom_previz"}


# --- faults ------------------------------------------------------------------------------------------
def test_unwritable_path_is_reported_and_simulation_goes_on(tmp_path):
    errors = []
    w = World(load_scene("paper_4_1_bond"))
    rec = WorldRecorder(w, "/proc/atom_previz_no/bag", on_error=errors.append)
    assert not rec.ok and len(errors) == 1 and "/proc/atom_previz_no/bag" in errors[0]
    w.step(10)
    assert rec.record_state() is False and rec.close() is None


@pytest.mark.parametrize("where", ["unwritable", "exists", "file"])
def test_run_into_an_unusable_record_folder_fails_before_the_first_step(tmp_path, where):
    d = {"unwritable": Path("/proc/atom_previz_no/bag"), "exists": tmp_path / "full", "file": tmp_path / "f"}[where]
    if where == "exists":
        d.mkdir()
        (d / "keep.txt").write_text("mine")
    elif where == "file":
        d.write_text("mine")
    p = subprocess.run([sys.executable, "-m", "atom_previz", "run", "paper_4_1_bond", "--steps", "50",
                        "--record", str(d)], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and p.stdout == ""  # no summary: not one step was taken
    assert p.stderr.count("\n") == 1 and str(d) in p.stderr and "Traceback" not in p.stderr
    if where != "unwritable":  # what was there is untouched
        assert (d / "keep.txt" if where == "exists" else d).read_text() == "mine"


def test_disk_full_is_reported_once_and_simulation_goes_on(tmp_path):
    errors = []
    w = World(load_scene("paper_4_6_nonrigid_strings"))
    rec = WorldRecorder(w, tmp_path / "full", on_error=errors.append)
    rec.record_state()

    def full(data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    rec.recorder.bag._stream.write = full
    for _ in range(100):  # crosses several chunk flushes
        w.step(rec.steps_until_due())
        rec.maybe_record_state()
    assert w.state.step > 300 and not rec.ok
    assert len(errors) == 1 and "No space left on device" in errors[0] and "recover" in errors[0]
    assert rec.close() is None


def test_existing_bag_is_not_overwritten(tmp_path, bag_dir):
    errors = []
    r = Recorder(on_error=errors.append)
    assert not r.open(bag_dir, {"/clock": "rosgraph_msgs/msg/Clock"})
    assert "already exists" in errors[0]
    assert Bag(bag_dir).counts()["/clock"] == 181


def _record_and_signal(tmp_path, sig, name="killed"):
    d = tmp_path / name
    p = subprocess.Popen([sys.executable, "-m", "atom_previz", "run", "paper_4_6_nonrigid_strings", "--steps",
                          "2000000", "--record", str(d)], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    f = d / f"{name}_0.mcap"
    import time

    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (f.is_file() and f.stat().st_size > 300_000):
        time.sleep(0.05)
    assert f.is_file(), "recording did not start"
    p.send_signal(sig)
    out, err = p.communicate(timeout=30)
    return d, p.returncode, out, err


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_sigint_sigterm_finish_the_bag(tmp_path, sig):
    import signal

    s = getattr(signal, sig)
    d, code, out, err = _record_and_signal(tmp_path, s)
    assert code == 128 + s, err
    assert sig in err and "Traceback" not in err
    bag = Bag(d)  # complete: summary, footer, metadata.yaml
    info = yaml.safe_load((d / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == bag.summary.statistics.message_count > 0
    from rosbags.rosbag2 import Reader

    with Reader(d) as r:
        assert sum(1 for _ in r.messages()) == info["message_count"]
    # the last state reached is in the bag
    counts = bag.counts()
    assert counts["/clock"] == counts[f"{NS}/cloud"] == counts[f"{NS}/markers"] == counts["/diagnostics"]


def test_sigkill_leaves_a_recoverable_bag(tmp_path):
    import signal

    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    d, code, _, _ = _record_and_signal(tmp_path, signal.SIGKILL)
    assert code == -signal.SIGKILL
    assert not (d / "metadata.yaml").exists()
    with pytest.raises(BagError, match="recover"):
        Bag(d)
    # what survived: complete chunks on disk right after the kill
    ends = []
    with open(d / "killed_0.mcap", "rb") as f:
        try:
            for rec in StreamReader(f, emit_chunks=True).records:
                if isinstance(rec, Chunk):
                    ends.append(rec.message_end_time)
        except Exception:  # noqa: BLE001 - the torn tail
            pass
    p = subprocess.run([sys.executable, "-m", "atom_previz", "recover", str(d)], capture_output=True, text=True,
                       cwd=ROOT)
    assert p.returncode == 0 and p.stdout.startswith("recovered"), p.stderr
    bag = Bag(d)
    info = yaml.safe_load((d / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["custom_data"]["recovered"] == "true"
    assert bag.summary.statistics.message_end_time == max(ends)
    from rosbags.rosbag2 import Reader

    with Reader(d) as r:
        clock = [t for c, t, _ in r.messages() if c.topic == "/clock"]
        assert len(clock) == info["topics_with_message_count"][2]["message_count"]
    steps = np.rint(np.array(clock) / 1e7).astype(int)
    assert steps[0] == 0 and np.all(np.diff(steps) <= 4)  # nothing missing before the last complete chunk


def test_recover_on_bad_input_is_one_line(tmp_path):
    p = subprocess.run([sys.executable, "-m", "atom_previz", "recover", str(tmp_path / "nothing")],
                       capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "junk_0.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(BagError):
        recover(tmp_path / "junk")


def test_render_filmstrip_plot_and_gif_from_a_bag_and_a_scene(bag_dir, tmp_path, capsys):
    from atom_previz.cli import main

    png = b"\x89PNG\r\n\x1a\n"
    assert main(["render", str(bag_dir), "-o", str(tmp_path / "f.png"), "--frames", "4", "--view", "iso"]) == 0
    assert (tmp_path / "f.png").read_bytes()[:8] == png
    assert main(["render", str(bag_dir), "--plot", "x", "--atoms", "ends", "-o", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").read_bytes()[:8] == png
    assert main(["render", str(bag_dir), "--gif", "--frames", "5", "-o", str(tmp_path / "a.gif")]) == 0
    assert (tmp_path / "a.gif").read_bytes()[:6] == b"GIF89a"
    from PIL import Image

    wide = ["render", str(bag_dir), "--gif", "--frames", "2", "--width", "640", "-o", str(tmp_path / "w.gif")]
    assert main(wide) == 0
    assert Image.open(tmp_path / "a.gif").size[0] == 400 and Image.open(tmp_path / "w.gif").size[0] == 640
    assert main(["render", str(bag_dir), "--gif", "--width", "3", "-o", str(tmp_path / "x.gif")]) == 2
    assert main(["render", "paper_4_1_bond", "--plot", "y", "--steps", "200", "-o", str(tmp_path / "s.png")]) == 0
    assert (tmp_path / "s.png").stat().st_size > 5000
    from atom_previz.record import render

    traj = render.from_bag(Bag(bag_dir))
    assert traj.components == ["left", "right"] and traj.steps[0] == 0 and traj.steps[-1] == 600
    mid = int(traj.steps[len(traj.steps) // 2])
    assert render.choose_frames(traj, at=[0, mid, 600]) == [0, len(traj.steps) // 2, len(traj.steps) - 1]


def test_render_at_a_step_the_bag_does_not_hold_names_the_steps_it_holds(bag_dir, tmp_path):
    p = subprocess.run([sys.executable, "-m", "atom_previz", "render", str(bag_dir), "--at", "0,100,99999",
                        "-o", str(tmp_path / "f.png")], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and not (tmp_path / "f.png").exists()
    assert p.stderr.count("\n") == 1 and "--at 99999" in p.stderr and "Traceback" not in p.stderr
    assert "holds steps 0, " in p.stderr and ", 600 (" in p.stderr  # the first and the last recorded step
    from atom_previz.record import render

    s = int(render.from_bag(Bag(bag_dir)).steps[37])
    traj = render.from_bag(Bag(bag_dir), max_states=5, keep=[s])  # a strided read keeps the steps asked for
    assert s in traj.steps.tolist() and len(traj.steps) < 15
    traj = render.from_scene(load_scene("paper_4_1_bond"), 300, every=100, keep=[7, 250])
    assert traj.steps.tolist() == [0, 7, 100, 200, 250, 300]


def test_a_real_write_error_mid_run_is_reported_and_the_run_completes(tmp_path):
    """RLIMIT_FSIZE makes the kernel refuse writes past 300 kB (EFBIG), like a full disk."""
    import resource

    d = tmp_path / "limited"

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))

    p = subprocess.run([sys.executable, "-m", "atom_previz", "run", "paper_4_6_nonrigid_strings", "--steps", "1500",
                        "--record", str(d)], cwd=ROOT, capture_output=True, text=True, preexec_fn=limit)
    assert p.returncode == 4, p.stderr
    assert "ran         1500 steps" in p.stdout  # the simulation went on to the end
    assert p.stderr.count("\n") == 1 and "File too large" in p.stderr and "recover" in p.stderr
    r = recover(d)
    assert not r["was_complete"] and r["messages"] > 0
    assert abs(5 * Bag(d).counts()["/clock"] - r["messages"]) <= 4  # 5 messages a state


def test_render_greys_fixed_parts_and_draws_planes_from_a_scene_and_its_bag(tmp_path):
    """A fixed pole and a floor plane come through the bag's metadata as from the scene; the pole is greyed
    like its markers, and the floor is drawn under the atoms (a segment at its height in the side view, a
    rectangle around the atoms seen from above)."""
    from atom_previz.engine import load_scene_text
    from atom_previz.record import render
    from atom_previz.record.palette import marker_colors

    model = load_scene_text("""
        name: pole_and_floor
        tau: 0.01
        gravity: [0, 0, -9.81]
        planes:
          - {name: floor, point: [0, 0, -1], normal: [0, 0, 1]}
        components:
          - {name: rope, string: {count: 8, start: [-7, 0, 4], step: [2, 0, 0]}, bonds: {nearest: 1}}
          - {name: pole, string: {count: 3, start: [0, -2, 1], step: [0, 2, 0]}, fixed: true}
        collide: all
        """, "pole_and_floor.yaml")
    w = World(model)
    rec = WorldRecorder(w, tmp_path / "bag", rate=30.0)
    rec.record_state()
    w.step(30)
    rec.record_state()
    rec.close()
    pole = [c.name for c in model.components].index("pole")
    for traj in (render.from_scene(model, 30), render.from_bag(Bag(tmp_path / "bag"))):
        assert traj.fixed == model.fixed_components() == [pole]
        assert [name for name, _, _ in traj.planes] == list(model.plane_names) and len(traj.planes) == 1
        colours = render.atom_colors(traj)
        comp_rgb = marker_colors(model)
        np.testing.assert_allclose(colours[model.components[pole].start], comp_rgb[pole])
        np.testing.assert_allclose(colours[0], comp_rgb[traj.group[0]])
        _, point, normal = traj.planes[0]
        np.testing.assert_allclose(normal, model.plane_normal[0])
        x = traj.x
        side = render.plane_polygons(traj, "xz", x)[0]
        np.testing.assert_allclose(side[:, 1], point[2], atol=1e-9)  # edge-on: the floor's height
        assert side[:, 0].min() <= x[..., 0].min() - render.PLANE_PAD + 1e-9
        assert side[:, 0].max() >= x[..., 0].max() + render.PLANE_PAD - 1e-9
        top = render.plane_polygons(traj, "xy", x)[0]
        for k in (0, 1):
            assert top[:, k].min() <= x[..., k].min() - render.PLANE_PAD + 1e-9
            assert top[:, k].max() >= x[..., k].max() + render.PLANE_PAD - 1e-9
    render.filmstrip(traj, str(tmp_path / "strip.png"), frames=2, view="xz")
    render.animation(traj, str(tmp_path / "anim.gif"), frames=2, view="iso")
    assert (tmp_path / "strip.png").stat().st_size > 0 and (tmp_path / "anim.gif").stat().st_size > 0


def test_a_cloud_reads_the_same_from_its_cdr_bytes_as_from_the_message():
    """record/cloud.py reads a bag's clouds without ROS: the same array as from rclpy's decoded message."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import PointCloud2

    from atom_previz.engine import World, load_scene
    from atom_previz.record.cloud import cloud_array
    from atom_previz.ros import messages

    w = World(load_scene("gripper_lift"))
    w.step(30)
    for frame in ("world", "a/much/longer_frame"):  # string lengths move the alignment of what follows
        data = messages.point_cloud_cdr(w.model, w.state, 1.5, frame)
        a, b = cloud_array(data), cloud_array(deserialize_message(data, PointCloud2))
        assert a.shape == (80,) and a.tobytes() == b.tobytes()
    with pytest.raises(ValueError, match="not a PointCloud2|not little-endian"):
        cloud_array(b"\x00\x01\x00\x00\x05")
