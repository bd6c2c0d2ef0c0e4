"""``Light.shadow`` works under the EGL plugin: the switch finds the plugin's ``useShadowMap``,
shadows darken what they fall on and only that, the geometry does not move, and frames
depend only on their own flag."""

from __future__ import annotations

import numpy as np
import pytest

from vlink.data.egl_shadows import SYMBOL, EglShadowSwitch, elf_symbol, mapped_base
from vlink.data.render import KinectCamera, Light, connect, egl_plugin_path
from vlink.data.scene import add_ball, build_workspace
from vlink.data.workspace import KINECT_EYE, KINECT_TARGET, look_at
from vlink.errors import DataError


def test_elf_lookup_rejects_what_is_not_the_symbol(tmp_path):
    text = tmp_path / "not_elf.so"
    text.write_text("no ELF here")
    assert elf_symbol(str(text), SYMBOL) is None
    assert elf_symbol(str(tmp_path / "missing.so"), SYMBOL) is None
    assert mapped_base(str(text)) is None  # a file this process has not mapped
    assert not EglShadowSwitch(str(text)).available
    EglShadowSwitch(str(text)).set(False)  # unavailable: a no-op, not a crash


@pytest.fixture(scope="module")
def egl():
    try:
        c = connect("egl")
    except DataError:  # pragma: no cover - no EGL on this machine
        pytest.skip("EGL renderer unavailable")
    build_workspace(c)
    add_ball(c, np.array([0.6, 0.0, 0.95]), 0.08, (0.1, 0.2, 0.9, 1.0))
    yield c
    c.disconnect()


def test_the_plugin_symbol_is_found(egl):
    path = egl_plugin_path()
    assert path is not None
    value, size = elf_symbol(path, SYMBOL)
    assert size == 1 and value > 0
    assert egl.shadows is not None and egl.shadows.available


def test_shadows_darken_only_what_they_fall_on_and_leave_depth(egl):
    cam = KinectCamera.kinect_v2()
    T = look_at(np.array(KINECT_EYE), np.array(KINECT_TARGET))
    on1, d_on, _ = cam.render(egl, T, Light(direction=(0.0, 0.0, 1.0), shadow=True), False)
    off1, d_off, _ = cam.render(egl, T, Light(direction=(0.0, 0.0, 1.0), shadow=False), False)
    on2, _, _ = cam.render(egl, T, Light(direction=(0.0, 0.0, 1.0), shadow=True), False)
    off2, _, _ = cam.render(egl, T, Light(direction=(0.0, 0.0, 1.0), shadow=False), False)
    # each frame depends on its own flag only
    assert np.array_equal(on1, on2) and np.array_equal(off1, off2)
    changed = (on1 != off1).any(-1)
    assert changed.mean() > 0.01  # the ball and the arm cast shadows on table and floor
    lum_on = on1.astype(float).sum(-1)[changed]
    lum_off = off1.astype(float).sum(-1)[changed]
    assert np.median(lum_off - lum_on) > 0  # shadowed pixels are darker
    # the geometry is the same: depth agrees to the EGL depth buffer's resolution
    assert np.array_equal(d_on == 0, d_off == 0)
    assert np.abs(d_on - d_off).max() < 5e-4


def test_a_new_client_renders_the_same_frame_alike():
    """pybullet reloads the plugin for a client made after the last one closed; its switch
    is found again, and its shadowed and shadow-free frames are those of the first client."""
    cam = KinectCamera.kinect_v2()
    T = look_at(np.array(KINECT_EYE), np.array(KINECT_TARGET))
    images = []
    for _ in range(2):
        try:
            c = connect("egl")
        except DataError:  # pragma: no cover - no EGL on this machine
            pytest.skip("EGL renderer unavailable")
        try:
            build_workspace(c)
            add_ball(c, np.array([0.6, 0.0, 0.95]), 0.08, (0.1, 0.2, 0.9, 1.0))
            frames = [cam.render(c, T, Light(shadow=s), False)[0] for s in (False, True, False)]
            images.append(frames)
        finally:
            c.disconnect()
    for a, b in zip(*images, strict=True):
        assert np.array_equal(a, b)
    assert not np.array_equal(images[0][0], images[0][1])
