"""The node's topics, one table (as ros/params.PARAMETERS is for its parameters): name, type, QoS, latched,
direction. The sim node, the controller node, the recorder and the Foxglove server read it; docs/node.md's
topic table is tested against it. Pure data: no ROS import, so bags and pictures need no ROS.

Adding a topic is one entry here plus what builds (or takes) its messages.
"""
from __future__ import annotations

from dataclasses import dataclass

PUB, SUB = "pub", "sub"


@dataclass(frozen=True)
class Topic:
    key: str  # the short name code uses: TOPIC["cloud"]
    name: str  # relative to the node ("~/cloud") or absolute ("/clock")
    type: str  # "sensor_msgs/msg/PointCloud2"
    direction: str  # PUB: the node publishes it; SUB: the node takes it
    depth: int  # KEEP_LAST depth (every topic is reliable)
    latched: bool = False  # transient local: a late joiner gets the last message
    recorded: bool = True  # a bag holds it (a command topic: every command received, accepted or not)
    dds: bool = True  # on DDS; False: only Foxglove (a client publishes it, or the node sends it there) and bags
    robot: bool = False  # only in a scene with a robot (a urdf: component): published and recorded there
    description: str = ""

    def resolve(self, namespace: str) -> str:
        """The full name under a node's fully qualified name, e.g. /atom_previz/cloud."""
        if not self.name.startswith("~/"):
            return self.name
        ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
        return f"{ns}/{self.name[2:]}"


# in the order bags hold them (their channel ids)
TOPICS = (
    Topic("markers", "~/markers", "visualization_msgs/msg/MarkerArray", PUB, 1, latched=True,
          description="one SPHERE_LIST per component (scale 2.0 = atom diameter)"),
    Topic("cloud", "~/cloud", "sensor_msgs/msg/PointCloud2", PUB, 1, latched=True,
          description="x, y, z, vx, vy, vz float32; atom uint32; component uint16"),
    Topic("clock", "/clock", "rosgraph_msgs/msg/Clock", PUB, 1, description="simulation time"),
    Topic("diagnostics", "/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", PUB, 10,
          description="step, time, real-time factor, energy, momentum, contacts, commands, slips"),
    Topic("wrench", "~/wrench", "geometry_msgs/msg/WrenchStamped", SUB, 10,
          description="a force and torque on the component or actuator header.frame_id names"),
    Topic("actuators", "~/actuators", "std_msgs/msg/Float64MultiArray", SUB, 10,
          description="one force 3-vector per actuator, in scene order"),
    Topic("poses", "~/poses", "geometry_msgs/msg/PoseArray", PUB, 1, latched=True,
          description="one pose per component (centroid and Kabsch rotation)"),
    Topic("clicked_point", "/clicked_point", "geometry_msgs/msg/PointStamped", SUB, 10, recorded=False, dds=False,
          description="Foxglove's 3D panel publish tool: pokes the nearest component"),
    Topic("joint_states", "/joint_states", "sensor_msgs/msg/JointState", PUB, 10, robot=True,
          description="a robot's moving joints read from its atoms, with the cloud (scenes with a urdf: component)"),
    Topic("robot_description", "/robot_description", "std_msgs/msg/String", PUB, 1, latched=True, robot=True,
          description="the robot's URDF with absolute mesh URIs (scenes with one urdf: component)"),
    Topic("robot_model", "~/robot_model", "std_msgs/msg/String", PUB, 1, latched=True, robot=True,
          description="the robot's URDF in scene units (lengths times scale): what a URDF layer draws over the atoms"),
    Topic("tf", "/tf", "tf2_msgs/msg/TFMessage", PUB, 100, robot=True, dds=False,
          description="world -> every robot link, from its body's atoms (Foxglove and bags: tf2_msgs is not on PyPI)"),
    Topic("joint_commands", "~/joint_commands", "sensor_msgs/msg/JointState", SUB, 10, robot=True,
          description="name and one of position, velocity, effort: each named joint's motor keeps it"),
    Topic("joint_trajectory", "~/joint_trajectory", "trajectory_msgs/msg/JointTrajectory", SUB, 10, robot=True,
          description="joint targets in simulation time, as joint_trajectory_controller's topic takes them"),
)
TOPIC = {t.key: t for t in TOPICS}


def recorded(namespace: str, robot: bool = False) -> dict:
    """full topic name -> Topic of everything a bag of this node holds, in bag order (`robot`: a scene with a
    robot, whose bags hold its joint states and description too)."""
    return {t.resolve(namespace): t for t in TOPICS if t.recorded and (robot or not t.robot)}
