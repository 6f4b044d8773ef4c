"""The Foxglove layout shipped with the service (foxglove-layout/nxt-balance.json), built with the SDK's
layout classes (foxglove.layouts) so that it is checked against their schema, not hand-written JSON.

Left: phi, u and theta over time, phi and u beside the shadow model's (the design model in closed loop);
right: the robot in 3D (/scene, /tf), the Parameters panel (the live gains), the events (/log).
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
        fl.SplitItem(content=fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render="/log"))),
    ])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=plots), fl.SplitItem(proportion=2, content=side)]))


def layout_json() -> str:
    """The layout as a file (indented: it is read and diffed by people too)."""
    return json.dumps(json.loads(layout().to_json()), indent=2) + "\n"
