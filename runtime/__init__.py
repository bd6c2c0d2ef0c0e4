"""vlink.runtime: the deployed perception in the controller's loop (paper, sec. 4.1).

Render the simulated Kinect v2 frame, detect (ONNX), localise (sphere fit), gate and track,
and hand the controller timestamped obstacle estimates, in process or from ``vlink
perceive`` over TCP.

Importing this package does not import pybullet, onnxruntime or lerobot: the names below
are loaded on first use.
"""

from __future__ import annotations

from vlink.lazy import lazy_exports

_EXPORTS = {
    "PROTOCOL_VERSION": "vlink.runtime.protocol",
    "EstimateMsg": "vlink.runtime.protocol",
    "ObstacleMsg": "vlink.runtime.protocol",
    "SceneMsg": "vlink.runtime.protocol",
    "ProtocolError": "vlink.runtime.protocol",
    "encode": "vlink.runtime.protocol",
    "decode": "vlink.runtime.protocol",
    "EstimateServer": "vlink.runtime.transport",
    "EstimateClient": "vlink.runtime.transport",
    "TransportError": "vlink.runtime.transport",
    "PipelineConfig": "vlink.runtime.config",
    "TrackingConfig": "vlink.runtime.tracking",
    "BallTracker": "vlink.runtime.tracking",
    "PerceptionPipeline": "vlink.runtime.pipeline",
    "DetectorPerception": "vlink.runtime.perception",
    "RemotePerception": "vlink.runtime.perception",
    "RuntimePerceptionConfig": "vlink.runtime.perception",
    "make_detector_perception": "vlink.runtime.perception",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
