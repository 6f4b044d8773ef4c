"""The Foxglove layout shipped with the service (foxglove-layout/nxt-balance.json), built with the SDK's
layout classes (foxglove.layouts) so that it is checked against their schema, not hand-written JSON.

Left: phi, u and theta over time, phi and u beside the shadow model's (the design model in closed loop);
right: the robot in 3D (/scene, /tf), the Parameters panel (the live gains), a Teleop panel (drive it: a
geometry_msgs/Twist on /cmd_vel), the events (/log).
Works live (ws://127.0.0.1:8765) and on a downloaded MCAP file: the channels are the same.
"""
from __future__ import annotations

import json
from pathlib import Path

import foxglove.layouts as fl

SHIPPED = Path(__file__).resolve().parent.parent.parent / "foxglove-layout" / "nxt-balance.json"


def _plot(title: str, series: list[tuple[str, str]], y_label: str) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=path, label=label) for path, label in series], show_legend=True,
        show_plot_values_in_legend=True, x_axis_label="time", y_axis_label=y_label, time_window_mode="sliding",
        following_view_width=10.0))


def layout() -> fl.Layout:
    plots = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=_plot("body angle phi", [("/pendulum/state.phi", "phi (rad)"),
                                                      ("/pendulum/state.true_phi", "true phi (rad, simulated)"),
                                                      ("/pendulum/shadow.phi", "design model phi (rad, shadow)")],
                                   "rad")),
        fl.SplitItem(content=_plot("controller output u", [("/pendulum/state.u", "u (rad/s^2, or V on NXT plants)"),
                                                           ("/pendulum/state.volts", "motor volts (V)"),
                                                           ("/pendulum/shadow.u", "design model u (shadow)")], "u")),
        fl.SplitItem(content=_plot("wheel angle theta", [("/pendulum/state.theta", "theta (rad)"),
                                                         ("/pendulum/state.theta_dot", "theta_dot (rad/s)")],
                                   "rad, rad/s")),
    ])
    side = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=2, content=fl.ThreeDeePanel(title="robot (/scene, /tf)", config=fl.ThreeDeeConfig(
            follow_tf="axle"))),
        fl.SplitItem(content=fl.ParametersPanel(title="live controller (set gains here)")),
        # drives the robot through the live server's client publish (service/foxglove_server/teleop.py): 10 Hz
        # against the 0.5 s dead-man time, 0.2 m/s and 1 rad/s, a stop sent on release
        fl.SplitItem(content=fl.TeleopPanel(title="drive (Twist on /cmd_vel)", config=fl.TeleopConfig(
            topic="/cmd_vel", publish_rate=10.0, auto_send_stop_on_release=True,
            up_button=fl.TeleopButton(field="linear-x", value=0.2),
            down_button=fl.TeleopButton(field="linear-x", value=-0.2),
            left_button=fl.TeleopButton(field="angular-z", value=1.0),
            right_button=fl.TeleopButton(field="angular-z", value=-1.0)))),
        fl.SplitItem(content=fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render="/log"))),
    ])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=plots), fl.SplitItem(proportion=2, content=side)]))


def layout_json() -> str:
    """The layout as a file (indented: it is read and diffed by people too)."""
    return json.dumps(json.loads(layout().to_json()), indent=2) + "\n"
