"""Several EGL clients in one process: each draws its own scene, in its own GL context.

pybullet's EGL plugin makes a client's context current only when the client loads it
(vlink.data.egl_context). These tests make a second client B after A, which leaves B's
context current, and check that A still draws what it holds, exactly as a fresh client
does. Without ``BulletClient.make_current`` the first test's A draws none of the balls it
swaps in after B was made, and the second's A returns its last frame after B closes.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from vlink.data._bullet import p
from vlink.data.egl_context import EglContext
from vlink.data.render import BulletClient, KinectCamera, connect
from vlink.data.scene import add_ball, build_workspace
from vlink.data.workspace import kinect_T_world_cam
from vlink.errors import DataError

BALLS = [((0.5, -0.19, 0.46), 0.06, (0.1, 0.2, 0.9)), ((0.56, 0.15, 0.45), 0.03, (0.9, 0.9, 0.1))]
#: the same, with a new radius each: new meshes where pybullet reuses the body ids
BALLS2 = [(c, r - 0.01, rgb) for c, r, rgb in BALLS]
CAM = KinectCamera.kinect_v2()


def _egl_client() -> BulletClient:
    client = connect()
    if client.renderer != "egl":
        client.disconnect()
        pytest.skip("the GL contexts are EGL's")
    build_workspace(client)
    return client


def _frame(client: BulletClient) -> np.ndarray:
    return CAM.render(client, kinect_T_world_cam(), segmentation=False)[0]


def _with_balls(client: BulletClient, balls=BALLS) -> BulletClient:
    for centre, r, rgb in balls:
        add_ball(client, np.array(centre), r, (*rgb, 1.0), 3)
    return client


def _fresh_frame(balls) -> np.ndarray:
    """The balls' frame from a client made last (its context is the current one)."""
    c = _with_balls(_egl_client(), balls)
    try:
        return _frame(c)
    finally:
        c.disconnect()


def _swap(client: BulletClient, balls) -> BulletClient:
    """Remove the last ``len(balls)`` bodies (the balls), add ``balls``: the scene view's
    change of balls between episodes (pybullet reuses the freed body ids)."""
    client.make_current()
    n = p.getNumBodies(physicsClientId=client.id)
    for body in range(n - len(balls), n):
        p.removeBody(body, physicsClientId=client.id)
    return _with_balls(client, balls)


def test_balls_swapped_after_another_client_is_made_are_drawn() -> None:
    a = _with_balls(_egl_client())
    try:
        _frame(a)
        _frame(_swap(a, BALLS2))
        b = _egl_client()  # B's context is now the current one
        _frame(b)
        frame = _frame(_swap(a, BALLS))
        b.disconnect()
        np.testing.assert_array_equal(frame, _fresh_frame(BALLS))
    finally:
        a.disconnect()


def test_a_client_draws_its_scene_after_another_closes() -> None:
    a = _with_balls(_egl_client())
    try:
        before = _frame(a)
        b = _egl_client()
        _frame(b)
        b.disconnect()  # B's closeWindow leaves no context current
        add_ball(a, np.array((0.45, 0.0, 0.3)), 0.05, (0.9, 0.1, 0.1, 1.0), 3)
        after = _frame(a)
        assert (after != before).any(-1).sum() > 300, "A rendered its last frame after B closed"
    finally:
        a.disconnect()


def test_each_client_keeps_the_context_the_plugin_made_for_it() -> None:
    a = _egl_client()
    b = _egl_client()
    try:
        assert a.gl is not None and b.gl is not None
        assert a.gl.context != b.gl.context and a.gl.display == b.gl.display
        assert EglContext.current() == b.gl
        a.make_current()
        assert EglContext.current() == a.gl
    finally:
        b.disconnect()
        a.disconnect()


def test_a_client_drawn_from_another_thread_is_refused() -> None:
    """EGL lets a context be current in one thread at a time: a clear error, not a stale
    frame (the thread has no current context of its own)."""
    a = _egl_client()
    errors: list[BaseException] = []

    def draw() -> None:
        try:
            _frame(a)
        except BaseException as e:  # handed to the main thread
            errors.append(e)

    try:
        t = threading.Thread(target=draw)
        t.start()
        t.join()
        assert len(errors) == 1 and isinstance(errors[0], DataError)
        assert "current in another thread" in str(errors[0])
    finally:
        a.disconnect()


def test_tinyrenderer_clients_have_no_context_to_switch() -> None:
    c = connect("tiny")
    try:
        assert c.gl is None
        c.make_current()  # a no-op
    finally:
        c.disconnect()


def test_closing_a_client_from_another_thread_spares_that_threads_client() -> None:
    """A closed from a thread where A's context cannot be made current: the plugin would
    free A's GL objects in that thread's context, W's (their names agree), so vlink
    releases W's context first, and W draws on as before."""
    a = _egl_client()  # current in the main thread
    frames: list[np.ndarray] = []
    errors: list[BaseException] = []

    def in_worker() -> None:
        try:
            w = _with_balls(_egl_client())
            frames.append(_frame(w))
            a.disconnect()
            frames.append(_frame(w))
            w.disconnect()
        except BaseException as e:  # handed to the main thread
            errors.append(e)

    t = threading.Thread(target=in_worker)
    t.start()
    t.join()
    assert not errors, errors
    np.testing.assert_array_equal(frames[1], frames[0])
