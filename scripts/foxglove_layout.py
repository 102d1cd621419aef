"""Write config/foxglove/atom_previz.json, the Foxglove layout for `sim` (and `play --foxglove`), with the
layout model of foxglove-sdk (foxglove.layouts), so every panel and field name is one the SDK knows.

    python scripts/foxglove_layout.py [--check]   (--check: exit 1 if the shipped file differs)
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import foxglove.layouts as fl

OUT = Path(__file__).resolve().parent.parent / "config" / "foxglove" / "atom_previz.json"
NS = "/atom_previz"
JOINT_SERIES = 7  # a Panda's arm; a robot with more joints shows its first seven
WRENCH_TEMPLATE = {"header": {"frame_id": "COMPONENT_OR_ACTUATOR"},
                   "wrench": {"force": {"x": 0.0, "y": 0.0, "z": 10.0}, "torque": {"x": 0.0, "y": 0.0, "z": 0.0}}}


def diag(key: str, label: str) -> fl.PlotSeries:
    return fl.PlotSeries(value=f'/diagnostics.status[0].values[:]{{key=="{key}"}}.value', label=label, enabled=True)


def layout() -> fl.Layout:
    three_d = fl.ThreeDeePanel(title="atoms", config=fl.ThreeDeeConfig(
        follow_tf="world", fixed_frame="world",
        topics={f"{NS}/markers": fl.BaseRendererRosMarkerTopicSettings(visible=True),
                f"{NS}/cloud": fl.BaseRendererPointCloudTopicSettings(visible=True, point_size=4.0,
                                                                      color_mode="colormap", color_field="component"),
                # each component's pose (centroid + Kabsch rotation) as a frame of axes, 3 radii long
                f"{NS}/poses": fl.BaseRendererPosesTopicSettings(visible=True, type="axis", axis_scale=3.0)},
        # a robot scene's URDF in scene units (~/robot_model), each link placed by /tf, drawn over its atoms
        layers={"robot": fl.BaseRendererUrdfLayerSettings(
            visible=True, layer_id="foxglove.Urdf", instance_id="robot", label="robot (URDF)", source_type="topic",
            topic=f"{NS}/robot_model", control_mode="transforms", display_mode="visual", opacity=0.5)},
        publish=fl.ThreeDeePublishSettings(type="point", point_topic="/clicked_point")))
    plot = fl.PlotPanel(title="energy and real-time factor", config=fl.PlotConfig(
        paths=[diag("kinetic_energy", "kinetic energy"), diag("real_time_factor", "real-time factor")],
        show_legend=True, x_axis_val="timestamp"))
    joints = fl.PlotPanel(title="joint positions (a robot scene's /joint_states)", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"/joint_states.position[{k}]", label=f"joint {k}", enabled=True)
               for k in range(JOINT_SERIES)], show_legend=True, x_axis_val="timestamp"))
    publish = fl.PublishPanel(title="push a component", config=fl.PublishConfig(
        topic_name=f"{NS}/wrench", datatype="geometry_msgs/msg/WrenchStamped", button_text="push",
        value=json.dumps(WRENCH_TEMPLATE, indent=2)))
    calls = [fl.StackItem(size=1, panel=fl.ServiceCallPanel(title=name, config=fl.ServiceCallConfig(
        service_name=f"{NS}/{name}", request_payload=payload, button_text=name)))
        for name, payload in (("reset", "{}"), ("pause", '{"data": true}'), ("step", "{}"))]
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=three_d),
        fl.SplitItem(proportion=1, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=1, content=plot),
            fl.SplitItem(proportion=1, content=joints),
            fl.SplitItem(proportion=1, content=publish),
            fl.SplitItem(proportion=1, content=fl.StackContainer(panels=calls, title="services")),
            fl.SplitItem(proportion=1, content=fl.ParametersPanel(title="parameters")),
        ])),
    ]))


def text() -> str:
    return json.dumps(json.loads(layout().to_json()), indent=2) + "\n"


if __name__ == "__main__":
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()  # before any kernel runs, as every entry point does
    if "--check" in sys.argv:
        sys.exit(0 if OUT.read_text() == text() else 1)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(text())
    print(f"wrote {OUT}")
