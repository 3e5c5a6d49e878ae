"""The README's picture of the layout (hil/live/sr800-hil.json) drawn from a real log, with
matplotlib, because no Foxglove app runs here: the 3D panel's scene (the log's /robot boxes
placed by its /tf at one moment, the /paths line strips) and the joint and error plots.

    python -m tools.live_picture LOG OUT.png [--at SECONDS]
"""

from __future__ import annotations

import argparse
import json
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mcap.reader import make_reader  # noqa: E402

from hil.log.mcapio import read_log  # noqa: E402


def _messages(path: str, topic: str) -> list[tuple[int, dict]]:
    with open(path, "rb") as f:
        return [(m.log_time, json.loads(m.data)) for _, _, m in make_reader(f).iter_messages(topics=[topic])]


def _frames_at(tf: dict) -> dict[str, tuple[float, float, float]]:
    """World (base) x, y and heading of every frame, composing the FrameTransforms chain."""
    out = {"base": (0.0, 0.0, 0.0)}
    for t in tf["transforms"]:
        x, y, a = out[t["parent_frame_id"]]
        dx, dy = t["translation"]["x"], t["translation"]["y"]
        c, s = math.cos(a), math.sin(a)
        out[t["child_frame_id"]] = (x + dx * c - dy * s, y + dx * s + dy * c,
                                    a + 2 * math.atan2(t["rotation"]["z"], t["rotation"]["w"]))
    return out


def draw(path: str, out: str, at_s: float | None) -> None:
    log = read_log(path, frames=False)
    origin = log.metadata.get("time_origin_ns", 0)
    tfs = _messages(path, "/tf")
    at = origin + round((at_s if at_s is not None else log.records["t"][-1]) * 1e9)
    frames = _frames_at(min(tfs, key=lambda m: abs(m[0] - at))[1])
    robot = _messages(path, "/robot")[0][1]
    fig = plt.figure(figsize=(13, 6.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    for _, seg in _messages(path, "/paths"):
        for e in seg["entities"]:
            for line in e["lines"]:
                p = np.array([[q["x"], q["y"], q["z"]] for q in line["points"]])
                c = line["color"]
                wide = e["id"].startswith("reference")  # under the measured path, which it nearly hides
                ax.plot(p[:, 0], p[:, 1], p[:, 2], color=(c["r"], c["g"], c["b"]), lw=4 if wide else 1.2,
                        alpha=0.5 if wide else 1.0)
    for e in robot["entities"]:
        x, y, a = frames[e["frame_id"]]
        for box in e["cubes"]:
            length, cx = box["size"]["x"], box["pose"]["position"]["x"]
            x0, x1 = cx - length / 2, cx + length / 2
            c, s = math.cos(a), math.sin(a)
            ax.plot([x + x0 * c, x + x1 * c], [y + x0 * s, y + x1 * s],
                    [0.05, 0.05], color=(box["color"]["r"], box["color"]["g"], box["color"]["b"]), lw=9,
                    solid_capstyle="round")
        for cyl in e["cylinders"]:
            z, h = cyl["pose"]["position"]["z"], cyl["size"]["z"]
            ax.plot([x, x], [y, y], [z - h / 2, z + h / 2], color="0.25", lw=5)
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", zlim=(-0.4, 0.3),
           title=f"/robot placed by /tf at {(at - origin) * 1e-9:.1f} s;\n"
                 "/paths: reference (blue), measured (red)")
    ax.view_init(elev=35, azim=-60)
    r = log.records[log.records["flags"] == 0]  # tracking: no approach, no stop ramp
    t = r["t"]
    panels = [((r["q"], r["q_ref"]), "joints (rad)"), ((r["e"],), "error e (rad)")]
    for i, (series, label) in enumerate(panels):
        axp = fig.add_subplot(2, 2, 2 * (i + 1))
        for arr, style in zip(series, ("-", "--"), strict=False):
            axp.plot(t, arr[:, 0], style, lw=1, label=f"{label.split()[0]} 1")
            axp.plot(t, arr[:, 1], style, lw=1, label=f"{label.split()[0]} 2")
        axp.set(ylabel=label, xlabel="robot time (s)" if i else None)
        axp.grid(alpha=0.3)
    fig.suptitle(f"hil/live/sr800-hil.json drawn from {log.path.name} with matplotlib (not the Foxglove app)")
    fig.tight_layout()
    fig.savefig(out, dpi=90)


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("log")
    parser.add_argument("out")
    parser.add_argument("--at", type=float)
    args = parser.parse_args()
    draw(args.log, args.out, args.at)
