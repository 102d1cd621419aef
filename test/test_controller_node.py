"""The controller node over real DDS: survives a sim that is not up yet and a sim reset; the demo succeeds."""
import json
import subprocess
import sys

from ros_helpers import ROOT, Client, domain_id, ros_env, start_sim, stop


def start_controller(domain):
    return start_sim([], domain, cmd=[sys.executable, "-m", "atom_previz", "controller"])


def test_controller_waits_for_the_sim_and_survives_a_reset():
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger
    from rosgraph_msgs.msg import Clock

    domain = domain_id(101)
    ctl = start_controller(domain)  # before the sim exists
    client = Client(domain)
    sim = None
    try:
        client.subscribe(Float64MultiArray, "/atom_previz/actuators")
        client.spin_for(3.0)
        assert client.count["/atom_previz/actuators"] == 0 and ctl.poll() is None
        sim = start_sim(["pusher"], domain)
        msg = client.fresh("/atom_previz/actuators", timeout=40)
        assert len(msg.data) == 3 and any(abs(v) > 0 for v in msg.data)
        client.subscribe(Clock, "/clock")
        client.spin_until(lambda: "/clock" in client.last and client.last["/clock"].clock.sec >= 2, 30, "2 s sim")
        r = client.call(Trigger, "/atom_previz/reset", Trigger.Request())
        assert r.success
        n = client.count["/atom_previz/actuators"]
        client.spin_until(lambda: client.count["/atom_previz/actuators"] > n + 5, 20, "commands after the reset")
        assert ctl.poll() is None, stop(ctl)
    finally:
        client.close()
        if sim is not None:
            stop(sim)
        code, out, err = stop(ctl)
    assert "Traceback" not in err, err


def test_demo_succeeds_over_dds_and_its_bag_holds_the_commands(tmp_path):
    from atom_previz.record.reader import Bag

    domain = domain_id(105)
    bag = tmp_path / "demo_bag"
    r = subprocess.run([sys.executable, "-m", "atom_previz", "demo", "--json", "--record", str(bag)], cwd=ROOT,
                       capture_output=True, text=True, timeout=180, env=ros_env(domain, {"PYTHONPATH": str(ROOT)}))
    assert r.returncode == 0, r.stderr + r.stdout
    out = json.loads(r.stdout)
    assert out["success"] and out["score"] < 1.0 and out["sim_time"] >= 20.0
    assert out["commands"] > 100
    counts = Bag(bag).counts()
    assert counts["/atom_previz/actuators"] >= out["commands"] * 0.9, counts
    assert counts["/atom_previz/cloud"] > 20 * 25  # states at 30 Hz of simulation time


def test_controller_bad_weights_is_one_line(tmp_path):
    bad = tmp_path / "w.json"
    bad.write_text("not json")
    r = subprocess.run([sys.executable, "-m", "atom_previz", "controller", "--weights", str(bad)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60,
                       env=ros_env(domain_id(109), {"PYTHONPATH": str(ROOT)}))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "not a controller weights file" in r.stderr
