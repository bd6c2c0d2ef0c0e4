"""This process's shared perception resources, each built once and reused by every episode.

- :func:`shared_view`: the simulated Kinect's :class:`~vlink.runtime.scene_view.SceneView`
  per ``(renderer, depth_noise, shadows)`` (a pybullet client with an EGL context and the
  workspace's meshes: about a second to build; each frame sets the whole scene anyway);
- :func:`shared_detector`: the detector per model, threads and threshold (an onnxruntime
  session);
- :func:`shared_worker`: the one perception worker thread (frames are processed in order);
- :func:`shared_client`: the connection to ``vlink perceive`` per host and port.

The views are closed at exit (else pybullet closes their clients itself, and the EGL
plugin's goodbye line lands on the job's output).
"""

from __future__ import annotations

import atexit
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING

from vlink.detector import Detector
from vlink.runtime.model_path import load_detector, resolve_model
from vlink.runtime.transport import EstimateClient

if TYPE_CHECKING:  # pybullet loads (and prints its banner) only when a view is built
    from vlink.runtime.config import PipelineConfig, TransportConfig
    from vlink.runtime.scene_view import SceneView

_VIEWS: dict[tuple[str, bool, bool], SceneView] = {}
_DETECTORS: dict[tuple[str, str, int, float | None], Detector] = {}
_CLIENTS: dict[tuple[str, int], EstimateClient] = {}
_WORKER: dict[int, ThreadPoolExecutor] = {}  # by process id
_WORKER_LOCK = threading.Lock()


def shared_view(renderer: str, depth_noise: bool, shadows: bool = False) -> SceneView:
    """This process's :class:`SceneView` for ``(renderer, depth_noise, shadows)``, built once."""
    from vlink.runtime.scene_view import SceneView

    key = (renderer, depth_noise, shadows)
    if key not in _VIEWS:
        _VIEWS[key] = SceneView(renderer, depth_noise=depth_noise, shadows=shadows)
    return _VIEWS[key]


def _close_shared_views() -> None:
    from vlink.data._bullet import quiet_c_output

    with quiet_c_output():
        while _VIEWS:
            _VIEWS.popitem()[1].close()


atexit.register(_close_shared_views)


def shared_detector(cfg: PipelineConfig, kind: str = "onnx") -> Detector:
    """This process's detector for the config's model (an onnxruntime session, built once)."""
    key = (kind, resolve_model(cfg.model), cfg.threads, cfg.conf_threshold)
    if key not in _DETECTORS:
        _DETECTORS[key] = load_detector(cfg, kind)
    return _DETECTORS[key]


def shared_worker() -> ThreadPoolExecutor:
    """This process's one perception worker thread (frames are processed in order).

    Keyed by process id: a process forked from one that had a worker inherits the
    executor but not its thread, so it makes its own.
    """
    pid = os.getpid()
    with _WORKER_LOCK:
        if pid not in _WORKER:
            _WORKER[pid] = ThreadPoolExecutor(1, thread_name_prefix="vlink-perception")
        return _WORKER[pid]


def shared_client(tc: TransportConfig) -> EstimateClient:
    """This process's connection to ``vlink perceive`` at ``tc.host:tc.port``, made once.

    The perceptions of successive episodes share it (and its episode numbering, so an
    estimate still in flight from the last episode is never taken for this one's).
    """
    key = (tc.host, tc.port)
    if key not in _CLIENTS:
        _CLIENTS[key] = EstimateClient(tc.host, tc.port, reconnect_s=tc.reconnect_s)
    return _CLIENTS[key]


def forget_client(client: EstimateClient) -> None:
    """Drop ``client`` from the shared connections (the next perception reconnects)."""
    for k, c in list(_CLIENTS.items()):
        if c is client:
            del _CLIENTS[k]
