"""Wire format between the perception process and the controller's process (paper, sec. 4.1).

The paper's detection PC streams the obstacle's position to the master PC over TCP/IP.
vlink keeps that split: ``vlink perceive`` serves estimates, the controller's process reads
them. Each message is one *frame* on the byte stream::

    +----------------+-----------------------------------------+
    | length: u32 BE | payload: UTF-8 JSON object, length bytes |
    +----------------+-----------------------------------------+

A payload is a JSON object with ``"v": PROTOCOL_VERSION`` and ``"type"`` one of

``"estimate"`` (perception -> controller), :class:`EstimateMsg`::

    {"v": 1, "type": "estimate", "seq": 12, "episode": 0, "stamp_s": 0.43,
     "frame_stamp_s": 0.40,
     "obstacles": [{"center_world": [0.6, 0.1, 0.05], "radius": 0.05, "sigma": 0.004,
                    "class": "blue_ball", "score": 0.93, "track_id": 3, "last_seen_s": 0.40,
                    "velocity_world": [0.0, 0.0, 0.0]}]}

``"scene"`` (controller -> perception), :class:`SceneMsg`: what a simulated Kinect must see
to render its frame (in a real cell the camera sees the world and this message is not sent)::

    {"v": 1, "type": "scene", "seq": 12, "episode": 0, "stamp_s": 0.40,
     "q": [7 joint angles, rad],
     "balls": [{"class": "blue_ball", "center_world": [..], "radius": 0.05}]}

``"hello"`` (perception -> controller), :class:`HelloMsg`, the first message on every
connection: ``vlink perceive`` answers, and says whether it already serves another controller
(``busy``: it then closes the connection, as the estimates of one scene slot cannot serve two)::

    {"v": 1, "type": "hello", "seq": 0, "episode": 0, "stamp_s": 0.0, "busy": false}

Times are seconds on the sender's simulation clock (``stamp_s``: when the estimate was
published, which ``vlink perceive``, without the simulation's clock, gives as the frame's
stamp plus the wall seconds its analysis took; ``frame_stamp_s``: when the colour-depth
frame it comes from was taken), so ``stamp_s - frame_stamp_s`` is the perception latency; an
obstacle's ``last_seen_s`` is the frame that last saw it (older than ``frame_stamp_s`` while
a track is held through misses), and ``center_world`` is the centre at that time, moving at
``velocity_world`` [m/s] (zeros from the static tracker; optional on the wire, zeros when
absent).
``episode`` numbers the controller's episodes: the perception restarts its tracks when it
changes, and an estimate of another episode than the one running is ignored. Positions
are world (robot base) frame metres; ``sigma`` is the isotropic standard deviation of
``center_world`` [m]. An obstacle's ``last_seen_s`` after its estimate's ``frame_stamp_s`` is
malformed (a track cannot be seen after the frame; its age would be negative, fresh for ever).

:func:`decode` validates everything (types, finiteness, ranges, sizes) and raises
:class:`ProtocolError` on the first problem; the transport turns that into a dropout.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vlink.errors import VlinkError

PROTOCOL_VERSION = 1
#: Largest payload accepted [bytes]; a bigger length prefix is garbage, not a message.
MAX_PAYLOAD_BYTES = 1 << 16
#: Most obstacles (or balls) one message may carry.
MAX_ITEMS = 64
HEADER = struct.Struct(">I")


class ProtocolError(VlinkError, ValueError):
    """A frame or payload on the estimate stream is malformed; says what was wrong."""


N_JOINTS = 7  #: a scene's arm: the iiwa's joint angles, rad


@dataclass(frozen=True)
class ObstacleMsg:
    """One obstacle estimate: centre [m, world], radius [m], sigma [m], class, score in [0, 1]."""

    center_world: tuple[float, float, float]
    radius: float
    sigma: float
    class_name: str
    score: float
    track_id: int = -1
    last_seen_s: float = 0.0
    velocity_world: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def center(self) -> np.ndarray:
        """(3,) float64 copy of ``center_world``."""
        return np.array(self.center_world, dtype=np.float64)

    @property
    def velocity(self) -> np.ndarray:
        """(3,) float64 copy of ``velocity_world`` [m/s]."""
        return np.array(self.velocity_world, dtype=np.float64)


@dataclass(frozen=True)
class EstimateMsg:
    """Obstacles seen in the frame taken at ``frame_stamp_s``, published at ``stamp_s`` [s]."""

    seq: int
    stamp_s: float
    frame_stamp_s: float
    obstacles: tuple[ObstacleMsg, ...] = ()
    episode: int = 0


@dataclass(frozen=True)
class BallMsg:
    """A ball of the simulated scene: class, centre [m, world], radius [m]."""

    class_name: str
    center_world: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class SceneMsg:
    """The simulated world at ``stamp_s``: joint angles ``q`` [rad] and the balls."""

    seq: int
    stamp_s: float
    q: tuple[float, ...]
    balls: tuple[BallMsg, ...] = field(default_factory=tuple)
    episode: int = 0


@dataclass(frozen=True)
class HelloMsg:
    """The server's greeting on a new connection; ``busy``: it serves another controller."""

    busy: bool = False
    seq: int = 0
    stamp_s: float = 0.0
    episode: int = 0


Message = EstimateMsg | SceneMsg | HelloMsg


def to_payload(msg: Message) -> dict[str, Any]:
    """The JSON-ready dict of a message (the inverse of :func:`from_payload`)."""
    if isinstance(msg, EstimateMsg):
        return {
            "v": PROTOCOL_VERSION,
            "type": "estimate",
            "seq": msg.seq,
            "episode": msg.episode,
            "stamp_s": msg.stamp_s,
            "frame_stamp_s": msg.frame_stamp_s,
            "obstacles": [
                {
                    "center_world": [float(x) for x in o.center_world],
                    "radius": float(o.radius),
                    "sigma": float(o.sigma),
                    "class": o.class_name,
                    "score": float(o.score),
                    "track_id": int(o.track_id),
                    "last_seen_s": float(o.last_seen_s),
                    "velocity_world": [float(x) for x in o.velocity_world],
                }
                for o in msg.obstacles
            ],
        }
    if isinstance(msg, SceneMsg):
        return {
            "v": PROTOCOL_VERSION,
            "type": "scene",
            "seq": msg.seq,
            "episode": msg.episode,
            "stamp_s": msg.stamp_s,
            "q": [float(x) for x in msg.q],
            "balls": [
                {
                    "class": b.class_name,
                    "center_world": [float(x) for x in b.center_world],
                    "radius": float(b.radius),
                }
                for b in msg.balls
            ],
        }
    if isinstance(msg, HelloMsg):
        return {"v": PROTOCOL_VERSION, "type": "hello", "seq": msg.seq, "episode": msg.episode,
                "stamp_s": msg.stamp_s, "busy": bool(msg.busy)}  # fmt: skip
    raise TypeError(f"not a vlink message: {type(msg).__name__}")


def encode(msg: Message) -> bytes:
    """One length-prefixed frame: ``u32 BE length`` + compact UTF-8 JSON payload."""
    body = json.dumps(to_payload(msg), separators=(",", ":"), allow_nan=False).encode()
    if len(body) > MAX_PAYLOAD_BYTES:
        raise ProtocolError(f"message of {len(body)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    return HEADER.pack(len(body)) + body


def decode(payload: bytes) -> Message:
    """Parse and validate one payload (without its length prefix)."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise ProtocolError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    try:
        obj = json.loads(payload.decode("utf-8"))
    except (ValueError, RecursionError) as e:  # UnicodeDecodeError, JSONDecodeError, and
        # the ValueError of an integer past Python's 4300-digit limit
        raise ProtocolError(f"payload is not UTF-8 JSON: {e}") from None
    return from_payload(obj)


def from_payload(obj: Any) -> Message:
    """Validate a decoded JSON value into a message."""
    if not isinstance(obj, dict):
        raise ProtocolError(f"payload must be a JSON object, got {type(obj).__name__}")
    if obj.get("v") != PROTOCOL_VERSION:
        raise ProtocolError(f"protocol version {obj.get('v')!r}, expected {PROTOCOL_VERSION}")
    kind = obj.get("type")
    seq = _int(obj, "seq")
    episode = _int(obj, "episode")
    stamp = _float(obj, "stamp_s")
    if kind == "estimate":
        frame_stamp = _float(obj, "frame_stamp_s")
        obstacles = tuple(_obstacle(o) for o in _list(obj, "obstacles"))
        if any(o.last_seen_s > frame_stamp + 1e-9 for o in obstacles):
            raise ProtocolError(f"an obstacle's last_seen_s is after frame_stamp_s {frame_stamp}")
        return EstimateMsg(seq, stamp, frame_stamp, obstacles, episode)
    if kind == "hello":
        busy = obj.get("busy")
        if not isinstance(busy, bool):
            raise ProtocolError(f"field 'busy' must be true or false, got {busy!r}")
        return HelloMsg(busy, seq, stamp, episode)
    if kind == "scene":
        q = _list(obj, "q")
        if len(q) != N_JOINTS or not all(_is_num(x) for x in q):
            raise ProtocolError(f"scene.q must be a list of {N_JOINTS} finite numbers")
        balls = tuple(_ball(b) for b in _list(obj, "balls"))
        return SceneMsg(seq, stamp, tuple(float(x) for x in q), balls, episode)
    raise ProtocolError(f"unknown message type {kind!r}; expected 'estimate', 'scene' or 'hello'")


def _obstacle(o: Any) -> ObstacleMsg:
    if not isinstance(o, dict):
        raise ProtocolError("each obstacle must be a JSON object")
    radius, sigma, score = _float(o, "radius"), _float(o, "sigma"), _float(o, "score")
    if radius <= 0 or sigma < 0 or not 0.0 <= score <= 1.0:
        raise ProtocolError(f"obstacle radius {radius}, sigma {sigma}, score {score} out of range")
    tid = o.get("track_id", -1)
    if not isinstance(tid, int) or isinstance(tid, bool):
        raise ProtocolError("obstacle.track_id must be an integer")
    seen = _float(o, "last_seen_s")
    c = _vec3(o, "center_world")
    v = _vec3(o, "velocity_world") if "velocity_world" in o else (0.0, 0.0, 0.0)
    return ObstacleMsg(c, radius, sigma, _str(o, "class"), score, tid, seen, v)


def _ball(b: Any) -> BallMsg:
    if not isinstance(b, dict):
        raise ProtocolError("each ball must be a JSON object")
    radius = _float(b, "radius")
    if radius <= 0:
        raise ProtocolError(f"ball radius {radius} must be positive")
    return BallMsg(_str(b, "class"), _vec3(b, "center_world"), radius)


def _is_num(x: Any) -> bool:
    if not isinstance(x, int | float) or isinstance(x, bool):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:  # an integer too large for a float
        return False


def _float(d: dict[str, Any], key: str) -> float:
    x = d.get(key)
    if not _is_num(x):
        raise ProtocolError(f"field {key!r} must be a finite number, got {x!r}")
    return float(x)


def _int(d: dict[str, Any], key: str) -> int:
    x = d.get(key)
    if not isinstance(x, int) or isinstance(x, bool) or x < 0:
        raise ProtocolError(f"field {key!r} must be a non-negative integer, got {x!r}")
    return x


def _str(d: dict[str, Any], key: str) -> str:
    x = d.get(key)
    if not isinstance(x, str) or not 0 < len(x) <= 64:
        raise ProtocolError(f"field {key!r} must be a string of 1..64 characters")
    return x


def _list(d: dict[str, Any], key: str) -> list[Any]:
    x = d.get(key)
    if not isinstance(x, list) or len(x) > MAX_ITEMS:
        raise ProtocolError(f"field {key!r} must be a list of at most {MAX_ITEMS} items")
    return x


def _vec3(d: dict[str, Any], key: str) -> tuple[float, float, float]:
    x = d.get(key)
    if not isinstance(x, list) or len(x) != 3 or not all(_is_num(c) for c in x):
        raise ProtocolError(f"field {key!r} must be a list of 3 finite numbers")
    return (float(x[0]), float(x[1]), float(x[2]))


class FrameReader:
    """Incremental splitter of a byte stream into payloads.

    ``feed(data)`` returns the complete payloads now available; a partial frame waits for
    more bytes. A length prefix over :data:`MAX_PAYLOAD_BYTES` cannot be resynchronised
    from, so it raises :class:`ProtocolError` and the caller drops the connection.
    """

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[bytes]:
        self._buf += data
        out: list[bytes] = []
        while len(self._buf) >= HEADER.size:
            (n,) = HEADER.unpack_from(self._buf)
            if n > MAX_PAYLOAD_BYTES:
                self._buf.clear()
                raise ProtocolError(f"frame length {n} exceeds {MAX_PAYLOAD_BYTES} bytes")
            if len(self._buf) < HEADER.size + n:
                break
            out.append(bytes(self._buf[HEADER.size : HEADER.size + n]))
            del self._buf[: HEADER.size + n]
        return out

    @property
    def pending(self) -> int:
        """Bytes buffered towards an incomplete frame."""
        return len(self._buf)
