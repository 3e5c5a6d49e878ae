"""`hil plot` and `hil compare`'s figures on synthetic logs with known answers: every plot
over time shades the approach and marks the run's events, the torque clamp is the config's,
the per-lap RMS is inspect's, the weights split by net, the timing shows the deadline and
the SYNC jitter only in realtime, and an empty log still plots."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.collections import LineCollection
from synthetic_logs import records, write_log

from configs import load as load_config
from hil.log.channels import weights_dtype
from hil.log.mcapio import read_log
from hil.log.record import FLAG_STOPPING
from hil.offline import plot
from hil.offline.compare import compare_logs, compare_plots, format_compare
from hil.offline.summary import summarize_log

EVENTS = [(0.0, "control_start", "{}"), (14.5, "emcy", "node 2: EMCY 0x7120, error register 0x21"),
          (14.5, "safe_stop", "after cycle 14500: torque to zero, drives disabled")]


def _faulted(tmp_path, sets=(), weights=None, name="f.mcap"):
    r = records(14_550, approach=2000)
    r["flags"][14_500:] = FLAG_STOPPING
    return read_log(write_log(tmp_path / name, r, events=EVENTS, weights=weights,
                              config=load_config(sets=list(sets)), summary={"exit_reason": "emcy"}))


def _gid(ax, gid):
    return [a for a in ax.get_children() if a.get_gid() == gid]


def _event_times(ax) -> list[float]:
    lines = [a for a in _gid(ax, plot.EVENT_GID) if isinstance(a, LineCollection)]
    return sorted(float(seg[0][0]) for c in lines for seg in c.get_segments())


def test_every_plot_over_time_shades_the_approach_and_marks_the_fault(tmp_path):
    log = _faulted(tmp_path)
    run = [("run", log)]
    figures = {"torques": plot.fig_torques(run), "joints": plot.fig_joints(log), "error": plot.fig_error(run),
               "timing": plot.fig_timing(log)}
    over_time = {"torques": 2, "joints": 4, "error": 2, "timing": 1}   # the panels with a time axis
    for name, fig in figures.items():
        timed = [ax for ax in fig.axes if _gid(ax, plot.APPROACH_GID)]
        assert len(timed) == over_time[name], name
        for ax in timed:
            (span,) = _gid(ax, plot.APPROACH_GID)
            assert (span.get_x(), span.get_x() + span.get_width()) == pytest.approx((0.0, 2.0)), name
            assert _event_times(ax) == [14.5, 14.5], name   # emcy and safe stop, not control_start
            (stop,) = _gid(ax, plot.STOP_GID)
            assert stop.get_x() == pytest.approx(14.5)
        labels = [t.get_text() for ax in fig.axes for t in _gid(ax, plot.EVENT_GID) if hasattr(t, "get_text")]
        assert any("emcy + safe_stop: node 2: EMCY 0x7120" in s for s in labels), name
    (xy_marks,) = [a for ax in plot.fig_xy(run).axes[:1] for a in _gid(ax, plot.EVENT_GID)]
    assert xy_marks.get_xdata()[0] == log.records["xy"][14_500, 0]


def test_torque_limits_are_the_configs_clamp_and_legends_sit_outside_the_axes(tmp_path):
    log = _faulted(tmp_path, sets=["safety.torque_limit_nm=[80, 30]"])
    fig = plot.fig_torques([("run", log)])
    for ax, lim in zip(fig.axes, (80.0, 30.0), strict=True):
        ys = sorted(line.get_ydata()[0] for line in _gid(ax, plot.LIMIT_GID))
        assert ys == [-lim, lim]
    fig.canvas.draw()
    for ax in fig.axes:
        assert ax.get_legend().get_window_extent().x0 >= ax.get_window_extent().x1


def test_joint_error_panels_show_e_in_mrad_scaled_to_the_tracking_cycles(tmp_path):
    log = _faulted(tmp_path)
    fig = plot.fig_joints(log)
    right = [ax for ax in fig.axes if ax.get_ylabel().startswith("e")]
    assert [ax.get_ylabel() for ax in right] == ["e1 [mrad]", "e2 [mrad]"]
    for j, ax in enumerate(right):
        line = ax.get_lines()[0]
        assert np.array_equal(line.get_ydata(), log.records["e"][:, j] * 1e3)
        expected = 1.15 * abs(log.records["e"][5000, j]) * 1e3     # approach error (1 rad) off scale
        assert max(abs(v) for v in ax.get_ylim()) == pytest.approx(expected)


def test_magnified_xy_view_shows_the_normal_error_times_the_gain():
    t = np.linspace(0, 2 * np.pi, 1000, endpoint=False)
    ref = np.stack([0.1 * np.cos(t), 0.1 * np.sin(t)], axis=1)
    e_n, n = plot.normal_error(ref * 1.0002, ref)           # 20 µm outward on a 0.1 m circle
    assert np.abs(e_n) == pytest.approx(np.full(1000, 20e-6), rel=1e-3)
    assert plot.magnification([e_n], 0.2) == 1000.0         # 20 µm ×1000 = 20 mm on 0.2 m
    assert plot.magnification([e_n * 100], 0.2) == 10.0
    assert plot.magnification([np.zeros(3)], 0.2) == 1000.0


def test_error_figure_draws_inspects_per_lap_rms(tmp_path):
    r = records(32_000, approach=2000)
    lap = ((r["t"] - 2.0) // 10.0).astype(int)
    r["xy"] = r["xy_ref"] + np.stack([np.zeros(len(r)), (lap + 1) * 1e-5], axis=1)
    log = read_log(write_log(tmp_path / "l.mcap", r, summary={}))
    expected = [v * 1e6 for v in summarize_log(log)["per_lap_rms_cartesian_error_m"]]
    assert expected == pytest.approx([10.0, 20.0, 30.0])
    fig = plot.fig_error([("run", log)])
    steps = [seg[0][1] for ax in fig.axes for c in _gid(ax, "lap_rms") for seg in c.get_segments()]
    bars = [p.get_height() for ax in fig.axes for p in _gid(ax, "lap_rms_bars")]
    assert steps == pytest.approx(expected) and bars == pytest.approx(expected)


def test_weights_split_by_net_and_joint(tmp_path):
    m, md = 3, 2
    w = np.zeros(40, weights_dtype(4 * m + 2 * md))
    w["t"] = np.arange(40) * 0.1
    w["w"] = np.arange(40)[:, None] * np.arange(4 * m + 2 * md)[None, :]
    log = _faulted(tmp_path, weights=w, sets=[f"controller.dtsmnac.neurons={m}",
                                              f"controller.dtsmnac.neurons_delta={md}"])
    fig = plot.fig_weights(log)
    titles = [ax.get_title() for ax in fig.axes]
    assert titles == [f"{net} net, joint {j} ({n} weights)" for net, n in (("F̂", 3), ("Ĝ", 3), ("δ̂", 2))
                      for j in (1, 2)]
    first = [int(ax.get_lines()[0].get_ydata()[1]) for ax in fig.axes]
    assert first == [0, 3, 6, 9, 12, 14]                 # weight index at t = 0.1 s: the slices
    assert [len(ax.get_lines()) for ax in fig.axes] == [3, 3, 3, 3, 2, 2]
    assert all(_event_times(ax) == [14.5, 14.5] for ax in fig.axes)
    other = _faulted(tmp_path, weights=w, name="g.mcap")          # 32 neurons: 16 weights do not fit
    assert [ax.get_title() for ax in plot.fig_weights(other).axes] == ["weights (16; layout unknown)"]


@pytest.mark.parametrize("pacing", ["lockstep", "realtime"])
def test_timing_has_a_title_on_every_panel_the_deadline_and_jitter_only_in_realtime(tmp_path, pacing):
    log = _faulted(tmp_path, sets=[f"loop.pacing={pacing}"])
    fig = plot.fig_timing(log)
    shown = [ax for ax in fig.axes if ax.axison]
    assert all(ax.get_title() for ax in shown)
    assert [ax.get_title().startswith("SYNC-to-SYNC") for ax in shown].count(True) == (pacing == "realtime")
    deadlines = [ln for ax in shown for ln in _gid(ax, "deadline")]
    assert len(deadlines) == 3 + (pacing == "realtime")
    assert {ln.get_xdata()[0] for ln in deadlines if ln.get_xdata()[0] == ln.get_xdata()[1]} == {1000.0}


def test_plot_log_and_compare_write_every_figure(tmp_path):
    wd = weights_dtype(3)
    w = np.zeros(20, wd)
    w["t"] = np.arange(20) * 0.1
    w["w"] = np.arange(60).reshape(20, 3)
    a = write_log(tmp_path / "a.mcap", records(23_000, approach=2000), weights=w,
                  summary={"exit_reason": "done"})
    cfg = load_config(sets=["controller.kind=pid"])
    b = write_log(tmp_path / "b.mcap", records(23_000, approach=2000, e=(0.02, -0.04), dxy=(0.006, 0.008)),
                  config=cfg, summary={"exit_reason": "done"})
    pngs = plot.plot_log(a, tmp_path / "fig")
    assert {p.name for p in pngs} == set(plot.FIGURES)
    assert all(p.stat().st_size > 5000 and p.read_bytes()[:4] == b"\x89PNG" for p in pngs)
    d = compare_logs(a, b)
    assert d["metrics"]["rms_cartesian_error_m"]["ratio"] == pytest.approx(2.0)
    assert d["metrics"]["rms_joint_error_rad"]["ratio"] == pytest.approx([2.0, 2.0])
    assert [lap["ratio"] for lap in d["per_lap_rms_cartesian_error_m"]] == pytest.approx([2.0, 2.0])
    text = format_compare(d)
    assert "pid" in text and "dtsmnac" in text and "lap 2 RMS" in text
    cmp = compare_plots(a, b, tmp_path / "cmp")
    assert [p.name for p in cmp] == ["compare_xy.png", "compare_error.png", "compare_torques.png"]
    fig = plot.fig_torques([("A", read_log(a)), ("B", read_log(b))])
    diff = [ax for ax in fig.axes if ax.get_ylabel().startswith("Δτ")]
    assert [ax.get_ylabel() for ax in diff] == ["Δτ1 [N·m]", "Δτ2 [N·m]"]
    assert np.all(diff[0].get_lines()[0].get_ydata() == 0.0)   # the same torques: no difference


def test_an_empty_or_one_record_log_still_plots(tmp_path):
    for n in (0, 1):
        p = write_log(tmp_path / f"e{n}.mcap", records(n), summary={})
        assert {q.name for q in plot.plot_log(p, tmp_path / f"fig{n}")} == set(plot.FIGURES) - {"weights.png"}
