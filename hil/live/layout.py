"""The Foxglove layout shipped as hil/live/sr800-hil.json (package data: a pip install carries
it; `python -m hil.live.layout --path` prints where), built with foxglove-sdk's layout types:
the 3D view (robot model, frames, both tool paths) beside joint and error plots and the event
log. The same for a log and for a live run: both have these topics.

    python -m hil.live.layout > hil/live/sr800-hil.json
"""

from __future__ import annotations

import sys
from pathlib import Path

SHIPPED = Path(__file__).with_name("sr800-hil.json")


def layout_json() -> str:
    import foxglove.layouts as fl

    three_d = fl.ThreeDeePanel(title="SR-800 (measured pose, reference and tool paths)",
                               config=fl.ThreeDeeConfig(follow_tf="base", fixed_frame="base",
                                                        follow_mode="follow-none"))

    def plot(title: str, *series: tuple[str, str]) -> fl.PlotPanel:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=v, label=label) for v, label in series], show_legend=True))

    joints = plot("joints (rad)", ("/cycle.q[0]", "q1"), ("/cycle.q_ref[0]", "q1 ref"),
                  ("/cycle.q[1]", "q2"), ("/cycle.q_ref[1]", "q2 ref"))
    errors = plot("tracking error (rad)", ("/cycle.e[0]", "e1"), ("/cycle.e[1]", "e2"))
    torques = plot("torque sent (N·m)", ("/cycle.tau_cmd[0]", "tau1"), ("/cycle.tau_cmd[1]", "tau2"))
    events = fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render="/events"))
    right = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=joints), fl.SplitItem(content=errors), fl.SplitItem(content=torques),
        fl.SplitItem(content=events)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=three_d), fl.SplitItem(proportion=2, content=right)])).to_json()


if __name__ == "__main__":
    print(SHIPPED if sys.argv[1:] == ["--path"] else layout_json())
