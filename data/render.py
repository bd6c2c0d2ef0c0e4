"""The synthetic Kinect v2: a pinhole camera rendered through pybullet.

:class:`KinectCamera` renders colour, metric depth and the segmentation mask of a pybullet
world from a camera pose ``T_world_cam`` (OpenCV optical frame, docs/design.md). The OpenGL
projection is built from ``K`` (not from a field of view), so ``K`` is the camera's model:

    u = fx x/z + cx,  v = fy y/z + cy        (pixel indices, centre at integer coords)

An OpenGL pixel ``u`` spans NDC ``[2u/W - 1, 2(u+1)/W - 1]``, its centre at edge coordinate
``u + 1/2``. With the OpenGL eye frame ``(x, -y, -z)`` of the optical frame, this gives

    P[0,0] = 2 fx / W,   P[0,2] = 1 - (2 cx + 1) / W
    P[1,1] = 2 fy / H,   P[1,2] = (2 cy + 1) / H - 1      (row 0 = top of the image)
    P[2,2] = -(f + n)/(f - n),  P[2,3] = -2 f n/(f - n),  P[3,2] = -1

and the depth buffer ``d`` in [0, 1] linearises to ``z = f n / (f - d (f - n))``.

Shadows: ``Light.shadow`` switches the shadow map for both renderers; pybullet's EGL plugin
ignores the flag, so :mod:`vlink.data.egl_shadows` sets the plugin's own switch per frame
(the pass's cost: docs/decisions.md, "Shadows off by default").

Depth precision: the EGL plugin's depth buffer resolves only about 2^-16, i.e. a step of
``~1.5e-5 z^2 / n`` metres: with the default ``near = 0.4`` m a flat wall reads 0.02 mm off
at 1 m, 0.05 mm at 2 m, 0.1 mm at 3 m and 0.2 mm at 4.5 m (measured); with ``near = 0.1``
0.55 mm at 3 m. TinyRenderer's float buffer is exact to 1 um. Nothing nearer than
``near`` is drawn, which the Kinect's 0.5 m minimum range makes harmless.

The two renderers do not sample pixels alike: measured with a sphere fit (tests/
test_data_render.py), the EGL plugin samples pixel centres as above, while TinyRenderer's
image is shifted by (+1/2, -1/2) pixel. :data:`PIXEL_OFFSET` compensates per renderer, so
``K`` holds for whichever renderer is in use.

EGL (Mesa llvmpipe, ``EGL_PLATFORM=surfaceless``) is the faster of the two
(docs/decisions.md, "EGL first"); :func:`connect` tries it first and falls back to
TinyRenderer cleanly.

Several EGL clients in one process each draw in their own GL context, which the plugin
makes current only once: :meth:`BulletClient.make_current` makes it current again before
each frame and each change of the bodies (:mod:`vlink.data.egl_context`).

EGL does not survive ``fork``: a child of a process that has loaded the EGL plugin renders
frames through an inherited client that do not show its scene, and hangs making a new
context. Both are refused with a :class:`~vlink.errors.DataError` instead (:data:`FORKED_EGL`);
vlink's worker pools start with ``forkserver`` or ``spawn``.
"""

from __future__ import annotations

import contextlib
import functools
import os
import pkgutil
import warnings
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from vlink.data._bullet import p, quiet_c_output
from vlink.data.config import CameraConfig
from vlink.data.egl_context import EglContext
from vlink.data.egl_shadows import EglShadowSwitch
from vlink.errors import DataError, InputError
from vlink.geometry import check_K, intrinsics

#: Per-renderer shift (du, dv) [px] of the image it renders versus pixel-centre sampling.
PIXEL_OFFSET: dict[str, tuple[float, float]] = {"egl": (0.0, 0.0), "tiny": (0.5, -0.5)}

#: OpenCV optical frame -> OpenGL eye frame (flip y and z).
_CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])

FORKED_EGL = (
    "this process was forked from one that had set up the EGL renderer (process {pid}), "
    "and EGL does not survive a fork; start worker processes with multiprocessing's "
    "'forkserver' or 'spawn' method, or render with renderer 'tiny'"
)
#: the process that loaded the EGL plugin (None: none yet); a forked child inherits it
_EGL_PID: int | None = None


def _refuse_forked_egl() -> None:
    """DataError where this process was forked from one that had loaded the EGL plugin."""
    if _EGL_PID not in (None, os.getpid()):
        raise DataError(FORKED_EGL.format(pid=_EGL_PID))


@dataclass(frozen=True)
class BulletClient:
    """A pybullet DIRECT connection and the renderer it draws with (``"egl"`` or ``"tiny"``)."""

    id: int
    renderer: str
    #: the EGL plugin's shadow pass, found when this client loaded it (None: TinyRenderer)
    shadows: EglShadowSwitch | None = field(default=None, compare=False, repr=False)
    #: (width, height, shadow) already rendered once (see :meth:`KinectCamera.render`)
    warmed: set[tuple[int, int, bool]] = field(default_factory=set, compare=False, repr=False)
    #: its own GL context (None: TinyRenderer, or no libEGL to switch with)
    gl: EglContext | None = field(default=None, compare=False, repr=False)
    _closed: bool = field(default=False, init=False, compare=False, repr=False)

    def make_current(self) -> None:
        """Make this client's GL context current before pybullet draws or uploads for it
        (:mod:`vlink.data.egl_context`); a no-op for TinyRenderer."""
        if self.gl is not None:
            self.gl.make_current()

    def disconnect(self) -> None:
        """Close the connection, once (pybullet reuses ids), in the client's own GL context:
        the plugin frees its GL objects in whichever context is current."""
        if self._closed:
            return
        object.__setattr__(self, "_closed", True)
        if self.gl is not None and _EGL_PID == os.getpid():  # (a forked child: EGL hangs)
            try:
                self.make_current()
            except DataError:
                # current in another thread: free nothing in this thread's context, which
                # may be another client's (the plugin's GL names agree across clients)
                self.gl.release()
        _disconnect(self.id)


def _disconnect(cid: int) -> None:
    with contextlib.suppress(p.error), quiet_c_output():
        p.disconnect(physicsClientId=cid)


def connect(renderer: str = "auto") -> BulletClient:
    """Open a pybullet DIRECT client with the EGL renderer plugin, or TinyRenderer.

    Args:
        renderer: ``"auto"`` (EGL, else TinyRenderer), ``"egl"`` (fail if unavailable) or
            ``"tiny"``.
    """
    global _EGL_PID
    if renderer not in ("auto", "egl", "tiny"):
        raise InputError(f"renderer must be auto, egl or tiny, got {renderer!r}")
    if renderer != "tiny":
        _refuse_forked_egl()
    cid = p.connect(p.DIRECT)
    if renderer == "tiny":
        return BulletClient(cid, "tiny")
    os.environ.setdefault("EGL_PLATFORM", "surfaceless")
    path = egl_plugin_path()
    plugin = -1
    if path is not None:
        with contextlib.suppress(p.error), quiet_c_output():
            plugin = p.loadPlugin(path, "_eglRendererPlugin", physicsClientId=cid)
    if plugin >= 0:
        _EGL_PID = os.getpid()
    shadows = EglShadowSwitch(path) if plugin >= 0 and path is not None else None
    if shadows is not None:
        # the client's first image sets up the plugin's shadow map: always a shadowed one,
        # whatever the last client left the process-wide switch at
        shadows.set(True)
    with quiet_c_output():
        works = plugin >= 0 and _egl_works(cid)
    if works:
        # the plugin made the client's context current for its first image: keep it
        gl = EglContext.current()
        if gl is None:
            warnings.warn(
                "libEGL.so.1 cannot be reached through ctypes: with several EGL clients in "
                "this process, one may draw another's frames (vlink.data.egl_context)",
                RuntimeWarning,
                stacklevel=2,
            )
        return BulletClient(cid, "egl", shadows, gl=gl)
    _disconnect(cid)
    if renderer == "egl":
        raise DataError("the EGL renderer plugin could not be loaded (try camera.renderer=tiny)")
    return BulletClient(p.connect(p.DIRECT), "tiny")


@functools.cache
def egl_plugin_path() -> str | None:
    """File of pybullet's EGL renderer plugin (the ``eglRenderer`` extension), or None."""
    loader = pkgutil.get_loader("eglRenderer")
    return loader.get_filename() if loader is not None else None  # type: ignore[union-attr]


def _egl_works(cid: int) -> bool:
    try:
        w, h, *_ = p.getCameraImage(8, 8, renderer=p.ER_BULLET_HARDWARE_OPENGL, physicsClientId=cid)
    except p.error:
        return False
    return (w, h) == (8, 8)


@dataclass(frozen=True)
class Light:
    """pybullet's light: direction (world, towards the light), colour and shading coefficients."""

    direction: tuple[float, float, float] = (0.4, 0.2, 1.0)
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    distance: float = 4.0
    ambient: float = 0.6
    diffuse: float = 0.5
    specular: float = 0.1
    shadow: bool = True


#: depth-buffer values from here up are the far plane (no surface): EGL writes 1.0,
#: TinyRenderer the float32 below it
FAR_PLANE = np.nextafter(np.float32(1.0), np.float32(0.0))


class KinectCamera:
    """Pinhole RGB-D camera: ``K`` (3, 3) in pixel-index coordinates, ``width`` x ``height``.

    >>> cam = KinectCamera.kinect_v2()
    >>> cam.width, cam.height, round(float(cam.K[0, 0]))
    (512, 424, 365)
    """

    def __init__(
        self, K: NDArray[np.float64], width: int, height: int, near: float = 0.4, far: float = 8.0
    ) -> None:
        self.K = check_K(K)
        if width <= 0 or height <= 0:
            raise InputError(f"image size must be positive, got {width}x{height}")
        if not 0 < near < far:
            raise InputError(f"need 0 < near < far, got near={near}, far={far}")
        self.width, self.height, self.near, self.far = int(width), int(height), near, far

    @classmethod
    def kinect_v2(cls) -> KinectCamera:
        """The default Kinect v2 depth camera: 512x424, fx = fy = 365 (70.1 x 60.3 deg FOV)."""
        return cls(intrinsics(365.0, 365.0, 255.5, 211.5), 512, 424)

    @classmethod
    def from_config(cls, cfg: CameraConfig) -> KinectCamera:
        """From the ``camera`` section of a :class:`~vlink.data.config.SynthConfig`."""
        return cls(
            intrinsics(cfg.fx, cfg.fy, cfg.cx, cfg.cy), cfg.width, cfg.height, cfg.near, cfg.far
        )

    def projection_matrix(self, renderer: str = "egl") -> NDArray[np.float64]:
        """(4, 4) OpenGL projection from ``K`` (module docstring), for ``renderer``."""
        du, dv = PIXEL_OFFSET[renderer]
        fx, fy = self.K[0, 0], self.K[1, 1]
        cx, cy = self.K[0, 2] - du, self.K[1, 2] - dv
        W, H, n, f = self.width, self.height, self.near, self.far
        P = np.zeros((4, 4))
        P[0, 0], P[0, 1], P[0, 2] = 2 * fx / W, -2 * self.K[0, 1] / W, 1 - (2 * cx + 1) / W
        P[1, 1], P[1, 2] = 2 * fy / H, (2 * cy + 1) / H - 1
        P[2, 2], P[2, 3], P[3, 2] = -(f + n) / (f - n), -2 * f * n / (f - n), -1.0
        return P

    @staticmethod
    def view_matrix(T_world_cam: NDArray[np.float64]) -> NDArray[np.float64]:
        """(4, 4) OpenGL view matrix (world -> GL eye) of an OpenCV camera pose."""
        T = np.asarray(T_world_cam, dtype=np.float64)
        if T.shape != (4, 4):
            raise InputError(f"T_world_cam must have shape (4, 4), got {T.shape}")
        return np.linalg.inv(T @ _CV_TO_GL)

    def linearize(self, depth_buffer: NDArray[np.float32]) -> NDArray[np.float32]:
        """OpenGL depth buffer (H, W) in [0, 1] -> z [m]; background -> 0.

        Background is the far plane: EGL clears the buffer to 1.0, TinyRenderer to the
        float32 just below it (0.99999994), so both count (a surface there would be within
        half a millimetre of ``far``, far beyond the Kinect's range).
        """
        d = np.asarray(depth_buffer, dtype=np.float32)
        n, f = np.float32(self.near), np.float32(self.far)
        # float32 throughout: the buffer is float32, and the cancellation in f - d (f - n)
        # costs ~1e-6 relative, micrometres at the Kinect's 4.5 m
        z = (f * n) / (f - d * (f - n))
        z[d >= FAR_PLANE] = 0.0
        return z

    def render(
        self,
        client: BulletClient,
        T_world_cam: NDArray[np.float64],
        light: Light | None = None,
        segmentation: bool = True,
    ) -> tuple[NDArray[np.uint8], NDArray[np.float32], NDArray[np.int32] | None]:
        """Render one frame.

        Returns:
            ``rgb`` (H, W, 3) uint8, ``depth_m`` (H, W) float32 z along the optical axis [m]
            (0 where nothing is hit), ``seg`` (H, W) int32 pybullet body unique id (-1 none),
            or None with ``segmentation=False``, which skips the renderer's mask pass (about
            8 % of an EGL frame; rgb and depth are the same).
        """
        if client.renderer == "egl":
            _refuse_forked_egl()
        light = light or Light()
        key = (self.width, self.height, light.shadow)
        if key not in client.warmed:
            # The first image of a client (per size, and the first one with shadows) is
            # shaded without the shadow map of the current frame; render it twice so every
            # frame's pixels depend on that frame only.
            client.warmed.add(key)
            self.render(client, T_world_cam, light, segmentation)
        view = self.view_matrix(T_world_cam)
        proj = self.projection_matrix(client.renderer)
        flag = p.ER_BULLET_HARDWARE_OPENGL if client.renderer == "egl" else p.ER_TINY_RENDERER
        client.make_current()
        if client.shadows is not None:
            client.shadows.set(light.shadow)
        with quiet_c_output():  # the EGL plugin prints on a new framebuffer size
            _, _, rgba, dbuf, seg = p.getCameraImage(
                self.width,
                self.height,
                viewMatrix=view.T.ravel().tolist(),  # column-major, as OpenGL
                projectionMatrix=proj.T.ravel().tolist(),
                lightDirection=list(light.direction),
                lightColor=list(light.color),
                lightDistance=light.distance,
                shadow=int(light.shadow),
                lightAmbientCoeff=light.ambient,
                lightDiffuseCoeff=light.diffuse,
                lightSpecularCoeff=light.specular,
                renderer=flag,
                flags=0 if segmentation else p.ER_NO_SEGMENTATION_MASK,
                physicsClientId=client.id,
            )
        H, W = self.height, self.width
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(H, W, 4)[..., :3].copy()
        depth = self.linearize(np.asarray(dbuf, dtype=np.float32).reshape(H, W))
        if rgb.shape != (H, W, 3):
            raise DataError(f"renderer returned an image of shape {rgb.shape}")
        if not segmentation:
            return rgb, depth, None  # background is already 0 (depth buffer at the far plane)
        seg = np.asarray(seg, dtype=np.int32).reshape(H, W)
        depth[seg < 0] = 0.0
        return rgb, depth, seg
