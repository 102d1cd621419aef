"""The `controller` node: a trained MLP policy, or a scripted controller, in the loop over ROS 2.

    ros2 run atom_previz controller [--weights FILE] [--rate HZ] [--sim /atom_previz]
    ros2 run atom_previz controller --script gripper_lift      (a scripted controller, control/scripted.py)
    python -m atom_previz controller ...          (both start in atom_previz/commands/controller.py)

Subscribes the sim's `~/cloud` (atom positions and velocities, component
index per point), computes the task's features (or the script's servo forces
at the cloud's time), and publishes one force
3-vector per actuator on the sim's `~/actuators` at `rate` Hz of simulation
time (the cloud's stamps). A script's joint keyframes (a robot scene) go to the sim's `~/joint_trajectory`
once, on the first cloud, as one trajectory from then (and again after a reset). It waits for a sim that is
not up yet, and when the sim is reset (its time goes backwards) it simply carries on from the new state.
"""
from __future__ import annotations

import math

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray

from atom_previz.control import MLP, Script, ScriptError, tasks
from atom_previz.engine import SceneError, load_scene
from atom_previz.ros import messages, qos
from atom_previz.topics import TOPIC



class StartupError(RuntimeError):
    pass


def default_weights() -> str:
    from atom_previz.engine.resources import packaged_file

    p = packaged_file("controllers/pusher_mlp.json")
    return str(p) if p else "config/controllers/pusher_mlp.json"


class ControllerNode(Node):
    def __init__(self, weights: str | None = None, rate: float = 20.0, sim: str = "/atom_previz",
                 script: str | None = None, **kw):
        super().__init__("atom_previz_controller", **kw)
        weights = self.declare_parameter("weights", weights or default_weights()).value
        script = str(self.declare_parameter("script", script or "").value)
        self.rate = float(self.declare_parameter("rate", float(rate)).value)
        sim = str(self.declare_parameter("sim", sim).value).rstrip("/")
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise StartupError(f"parameter rate: must be a positive number of Hz, got {self.rate!r}")
        self.last = -math.inf
        self.sent = 0
        self.script = None
        if script:
            self._load_script(script)
            what = f"script {script}"
        else:
            self._load_weights(weights)
            what = str(weights)
        actuators, cloud = TOPIC["actuators"], TOPIC["cloud"]  # the sim's topics, its QoS (atom_previz.topics)
        self.pub = self.create_publisher(Float64MultiArray, actuators.resolve(sim), qos.offered(actuators))
        self.trajectory_pub = None
        self.trajectory_sent = False
        if self.script is not None and self.script.trajectory is not None:
            from trajectory_msgs.msg import JointTrajectory

            t = TOPIC["joint_trajectory"]
            self.trajectory_pub = self.create_publisher(JointTrajectory, t.resolve(sim), qos.offered(t))
        self.sub = self.create_subscription(PointCloud2, cloud.resolve(sim), self._on_cloud, qos.requested(cloud))
        self.get_logger().info(f"controller: {what} -> {sim}/actuators at {self.rate:g} Hz (sim time)")

    def _load_script(self, script: str) -> None:
        try:
            s = Script.load(script)
            model = load_scene(s.scene)
            self.script = s.controller(model)
        except (ScriptError, SceneError) as e:
            raise StartupError(f"parameter script: {e}") from None
        self.n_atoms = model.n_atoms

    def _load_weights(self, weights: str) -> None:
        try:
            self.net, meta = MLP.load(weights)
        except ValueError as e:
            raise StartupError(f"parameter weights: {e}") from None
        if meta.get("task") != "push":
            raise StartupError(f"parameter weights: {weights}: task {meta.get('task')!r} is not one this "
                               "controller knows (push)")
        try:
            model = load_scene(meta.get("scene", "pusher"))
        except SceneError as e:
            raise StartupError(str(e)) from None
        names = [c.name for c in model.components]
        self.hand, self.puck = names.index("hand"), names.index("puck")
        self.n_actuators = len(model.actuators)

    def _on_cloud(self, msg: PointCloud2) -> None:
        t = messages.to_seconds(msg.header.stamp)
        if t < self.last:  # the sim was reset or restarted
            self.last = -math.inf
            self.trajectory_sent = False
        if self.trajectory_pub is not None and not self.trajectory_sent \
                and self.trajectory_pub.get_subscription_count() > 0:  # sent once the sim listens: not lost
            self._send_trajectory()
        if t - self.last < 1.0 / self.rate - 1e-9:
            return
        try:
            a = messages.cloud_array(msg)
        except Exception as e:  # noqa: BLE001 - a malformed cloud is skipped, not fatal
            self.get_logger().warning(f"~/cloud: cannot decode ({e}); skipped", throttle_duration_sec=2.0)
            return
        comp = a["component"]
        x = np.stack([a["x"], a["y"], a["z"]], axis=1).astype(np.float64)
        v = np.stack([a["vx"], a["vy"], a["vz"]], axis=1).astype(np.float64)
        if self.script is not None:
            atom = np.asarray(a["atom"], dtype=np.int64)
            if atom.size != self.n_atoms or atom.min() < 0 or atom.max() >= self.n_atoms:
                self.get_logger().warning(f"~/cloud: {atom.size} atoms, the script's scene has {self.n_atoms}; "
                                          "skipped", throttle_duration_sec=2.0)
                return
            if not self.script.actuators:  # joints only: the trajectory drives them
                self.last = t
                return
            xs, vs = np.empty_like(x), np.empty_like(v)
            xs[atom], vs[atom] = x, v
            self._publish(self.script.forces_from_atoms(t, xs, vs), t)
            return
        h, p = comp == self.hand, comp == self.puck
        if not h.any() or not p.any():
            return
        f = tasks.features(x[p].mean(axis=0), v[p].mean(axis=0), x[h].mean(axis=0), v[h].mean(axis=0))
        self._publish(tasks.forces_from_action(self.net(f)), t)

    def _send_trajectory(self) -> None:
        """The script's joint keyframes as one JointTrajectory (stamp 0: from when the sim takes it)."""
        from builtin_interfaces.msg import Duration
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        names, times, positions = self.script.trajectory
        points = [JointTrajectoryPoint(positions=[float(q) for q in row], time_from_start=Duration(
            sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))) for t, row in zip(times, positions)]
        self.trajectory_pub.publish(JointTrajectory(joint_names=list(names), points=points))
        self.trajectory_sent = True
        self.get_logger().info(f"controller: joint trajectory of {len(points)} points for {', '.join(names)} sent")

    def _publish(self, forces: np.ndarray, t: float) -> None:
        self.pub.publish(Float64MultiArray(data=[float(c) for c in forces.ravel()]))
        self.last = t
        self.sent += 1
