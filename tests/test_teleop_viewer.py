"""``vlink teleop --viewer rerun[:FILE.rrd]``: a live session, headless, streamed to an .rrd
and read back with rerun's own API (``rerun.dataframe``)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from teleop_helpers import SCENE, session_config

from vlink.runtime.viewer import RerunView, ViewerSpec

T = "/teleop/"


def _read(path: Path, contents: str):
    import rerun.dataframe as rdf

    rec = rdf.load_recording(str(path))
    return rec.view(index="session_time", contents=contents).select().read_all()


def _column(table, name: str) -> list:
    return [v for v in table.column(name).to_pylist() if v is not None]


def _start(s, timeout_s: float = 20.0) -> None:
    """Attach the keyboard and press Start once the device has been read."""
    s.inbox.attach()
    s.inbox.on_keys([], 1)
    end = time.monotonic() + timeout_s
    while s.mode != "running" and time.monotonic() < end:
        time.sleep(0.02)
        s.command("start")
    assert s.mode == "running", s.message


def _drive(s, seconds: float) -> float:
    """Hold ArrowLeft for ``seconds`` of wall time; the seconds it ran."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        s.inbox.on_keys(["ArrowLeft"], s.inbox.seq + 1)
        time.sleep(0.05)
    return time.perf_counter() - t0


def test_a_live_session_streams_its_own_ticks_decimated_to_the_viewer_rate(tmp_path):
    from vlink.teleop.session import Session
    from vlink.teleop.vision import jpeg

    rate = 10.0
    cfg = session_config(tmp_path, screens={"viewer_rate_hz": rate})
    rrd = tmp_path / "live.rrd"
    born = time.perf_counter()
    s = Session(cfg, tmp_path / "out", workers=False, viewer=ViewerSpec(rrd))
    booked: list[tuple[np.ndarray, float, float]] = []
    on_tick = s._on_tick

    def spy(tick):  # every tick the session booked: tool point, active, force [N]
        res = tick.result
        booked.append((tick.p_next.copy(), res.mode == "shared", np.linalg.norm(res.force)))
        return on_tick(tick)

    s._on_tick = spy
    screen = jpeg(np.full((212, 256, 3), 90, np.uint8), 70)
    try:
        _start(s)
        ran = _drive(s, 1.0)
        # a Kinect screen as the worker sends it (the oracle's frame is the screen's size)
        s._on_reply({"timings": {}, "jpegs": {0: screen}, "boxes": [([10, 20, 50, 60], "oracle",
                     1.0)], "input_seq": 0, "t": 0.0})  # fmt: skip
        ran += _drive(s, 0.2)
        s.command("stop")
        steps = s.steps
    finally:
        s.close()
    lived = time.perf_counter() - born
    assert not s.view.failed
    t = _read(rrd, "/teleop/**")
    tool = np.array([row[0] for row in _column(t, T + "tool:Points3D:positions")])
    # decimated: at most the viewer's rate over the running time (+ the last tick at close),
    # far fewer than the loop's ticks (a starved view thread on a loaded machine logs fewer,
    # never more)
    assert 1 <= len(tool) <= rate * ran + 2, (len(tool), ran)
    assert len(tool) < steps / 2 and len(booked) == steps
    # each logged tool point is one the session booked, in its order, and the tool moved
    gap = np.linalg.norm(tool[:, None, :] - np.array([b[0] for b in booked])[None], axis=2)
    assert gap.min(axis=1).max() < 1e-6
    ticks = gap.argmin(axis=1)
    assert np.all(np.diff(ticks) > 0)
    assert tool[-1, 1] - tool[0, 1] > 0.01
    assert s.view.ticks == len(tool)
    # on the session's clock: seconds since it began, increasing
    at = np.array(
        [
            v.total_seconds()
            for v, p in zip(
                t.column("session_time").to_pylist(),
                t.column(T + "tool:Points3D:positions").to_pylist(),
                strict=True,
            )
            if p
        ]
    )
    assert np.all(np.diff(at) > 0) and 0 < at[0] and at[-1] < lived
    # the arm's strip runs from the base through rigid links to the tool
    arms = [np.array(row[0]) for row in _column(t, T + "arm:LineStrips3D:strips")]
    assert len(arms) == len(tool)
    np.testing.assert_allclose([a[-1] for a in arms], tool, atol=1e-6)  # the tick's joints
    lengths = np.array([np.linalg.norm(np.diff(a, axis=0), axis=1) for a in arms])
    np.testing.assert_allclose(lengths, lengths[:1].repeat(len(lengths), 0), atol=1e-5)
    assert lengths[0].sum() > 0.9  # the iiwa's reach, not a point
    active = np.array([r[0] for r in _column(t, T + "active:Scalars:scalars")])
    force = np.array([r[0] for r in _column(t, T + "force:Scalars:scalars")])
    assert list(active) == [float(booked[i][1]) for i in ticks] and active.max() == 1.0
    np.testing.assert_allclose(force, [booked[i][2] for i in ticks], rtol=1e-6)
    links = t.column(T + "virtual_link:LineStrips3D:strips").to_pylist()
    for a, strips, p in zip(active, [x for x in links if x is not None], tool, strict=True):
        assert (len(strips) > 0) == (a == 1.0)  # a segment only while the chain acts
        for seg in strips:
            np.testing.assert_allclose(seg[0], p, atol=1e-6)
    balls = _column(t, T + "balls:Points3D:positions")[-1]
    radii = _column(t, T + "balls:Points3D:radii")[-1]
    i = int(np.argmin(np.linalg.norm(np.array(balls) - SCENE["obstacles"][0]["center"], axis=1)))
    np.testing.assert_allclose(balls[i], SCENE["obstacles"][0]["center"], atol=1e-6)
    assert radii[i] == pytest.approx(0.05)
    assert len(balls) == 2  # the obstacle and the goal (a scenes file's trial)
    estimates = _column(t, T + "estimates:Points3D:positions")
    assert len(estimates[-1]) == 1  # the oracle: the obstacle
    np.testing.assert_allclose(estimates[-1][0], SCENE["obstacles"][0]["center"], atol=0.05)
    k = _read(rrd, "/kinect/**")
    assert _column(k, "/kinect/rgb:EncodedImage:blob")[0] is not None
    boxes = _column(k, "/kinect/rgb/boxes:Boxes2D:half_sizes")
    np.testing.assert_allclose(boxes[0], [[20.0, 20.0]])
    assert s.view.screens == 1


def test_kinect_boxes_are_scaled_to_the_screen(tmp_path):
    rrd = tmp_path / "k.rrd"
    view = RerunView(ViewerSpec(rrd), "vlink test")
    view.kinect_screen(0.5, b"\xff\xd8", [([100, 40, 300, 120], "blue_ball", 0.9)], (0.5, 0.25))
    view.close()
    k = _read(rrd, "/kinect/**")
    np.testing.assert_allclose(_column(k, "/kinect/rgb/boxes:Boxes2D:centers")[0], [[100, 20]])
    np.testing.assert_allclose(_column(k, "/kinect/rgb/boxes:Boxes2D:half_sizes")[0], [[50, 10]])
    assert _column(k, "/kinect/rgb/boxes:Boxes2D:labels")[0] == ["blue_ball 0.90"]


@pytest.mark.parametrize("where", ["open", "log"])
def test_a_failing_view_is_said_once_and_the_session_goes_on(tmp_path, capsys, monkeypatch, where):
    from vlink.teleop.session import Session

    def boom(*args, **kwargs):
        raise RuntimeError("no viewer here")

    monkeypatch.setattr(RerunView, "__init__" if where == "open" else "teleop_tick", boom)
    cfg = session_config(tmp_path, screens={"viewer_rate_hz": 20.0})
    s = Session(cfg, None, workers=False, viewer=ViewerSpec(tmp_path / "f.rrd"))
    try:
        _start(s)
        _drive(s, 0.3)
        steps = s.steps
        _drive(s, 0.3)
        waited = 0.0
        while not s.view.failed and waited < 30.0:  # a condition, not a sleep: under load
            waited += _drive(s, 0.1)  # the view's thread may log late
        assert s.mode == "running" and s.steps > steps  # the arm is still driven
        assert s.view.failed and s.view.view is None  # said while the session runs
        err = [ln for ln in capsys.readouterr().err.splitlines() if "rerun view" in ln]
    finally:
        s.close()
    assert s.view.ticks == 0
    assert err == ["vlink teleop: the rerun view failed (RuntimeError: no viewer here); the "
                   "session goes on without it"]  # fmt: skip
    assert "rerun view" not in capsys.readouterr().err  # once


def test_a_bad_viewer_is_refused_in_one_line_before_the_session(tmp_path, capsys):
    from vlink.cli import main

    out = tmp_path / "t"
    argv = ["teleop", "--out", str(out), "--viewer", "rerun:x.png", "--duration", "1"]
    assert main([*argv, "server.port=0"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--viewer" in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_with_the_detector_the_boxes_go_from_its_512x424_frame_to_the_screen(tmp_path):
    from vlink.teleop.session import Session

    cfg = session_config(tmp_path, sim={"perception_kind": "detector"})
    s = Session(cfg, None, workers=False, viewer=ViewerSpec(tmp_path / "d.rrd"))
    try:
        assert s.view.box_scale == (256 / 512, 212 / 424)  # screens.kinect_size 256x212
    finally:
        s.close()
