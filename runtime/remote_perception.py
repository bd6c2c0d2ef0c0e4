"""The controller's end of ``vlink perceive`` (``mode: tcp``).

Pipelined: the scene of frame k is sent as a :class:`~vlink.runtime.protocol.SceneMsg` at
its tick ``t_k``; its estimate is needed only at ``t_k + latency``, so the controller's
process keeps stepping while the perception process works. At the first control step at or
after ``t_k + latency`` it waits up to ``transport.frame_timeout_s`` (wall clock) for that
estimate; none by then (late, lost, garbled, peer dead) is a lost frame. A peer that is not
connected costs no wait. The latency is applied here, on the simulation clock.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vlink.controller.perception import ObstacleEstimate, PerceptionFigures, WorldState
from vlink.errors import ConfigError
from vlink.runtime.caches import forget_client, shared_client
from vlink.runtime.config import RuntimePerceptionConfig
from vlink.runtime.perception_stats import PerceptionStats, to_estimates, world_balls
from vlink.runtime.protocol import EstimateMsg, SceneMsg
from vlink.runtime.ticks import Ticks


class RemotePerception:
    """The controller's end of ``vlink perceive`` (module docstring).

    Args:
        cfg: the runtime perception config (``transport`` says where the server is).
        client: an :class:`~vlink.runtime.transport.EstimateClient` (default: a new one).
    """

    def __init__(self, cfg: RuntimePerceptionConfig, client: Any = None) -> None:
        self.cfg = cfg
        self.client = client or shared_client(cfg.transport)
        self.latency_s = cfg.latency_s + cfg.faults.extra_latency_s
        self.ticks = Ticks(cfg.rate_hz, 0.0, cfg.tracking.confirm_hits)
        # the camera of `vlink perceive`'s view: the Kinect v2 on its nominal mount
        from vlink.data.render import KinectCamera
        from vlink.data.workspace import kinect_T_world_cam

        cam = KinectCamera.kinect_v2()
        self.stats = PerceptionStats.seen_by(cam.K, (cam.width, cam.height), kinect_T_world_cam())
        self.episode = -1
        self._seq = 0
        #: (stamp, true obstacle centres) of the frames sent, estimate not yet collected
        self._in_flight: list[tuple[float, list[np.ndarray]]] = []

    def reset(self) -> None:
        self.episode = self.client.start_episode()
        self.ticks.reset()
        self._in_flight.clear()
        self.stats.mark()

    def estimates(self, t: float, world: WorldState) -> list[ObstacleEstimate]:
        if self.episode < 0:
            self.reset()
        for stamp in self.ticks.due(t):
            q = tuple(float(x) for x in world.q)
            msg = SceneMsg(self._seq, stamp, q, tuple(world_balls(world)), self.episode)
            self._seq += 1
            if self.client.send_scene(msg):
                self._in_flight.append((stamp, [b.center_world for b in world.obstacles]))
            else:
                self.stats.timeouts += 1
        while self._in_flight and self._in_flight[0][0] + self.latency_s <= t + 1e-12:
            stamp, truth = self._in_flight.pop(0)
            timeout = self.cfg.transport.frame_timeout_s if self.client.connected else 0.0
            got: EstimateMsg | None = self.client.wait_for(stamp, timeout)
            if got is None or abs(got.frame_stamp_s - stamp) > 1e-9:
                self.stats.timeouts += 1
                continue
            self.stats.frames += 1
            self.stats.score(truth, got.obstacles)
            self.ticks.deliver(to_estimates(got.obstacles))
        return self.ticks.current

    @property
    def delivered(self) -> bool:
        """Whether the server's tracker has had ``confirm_hits`` frames of this episode
        (:class:`~vlink.runtime.ticks.Ticks`: before, an empty list is no news)."""
        return self.ticks.delivered

    def figures(self) -> PerceptionFigures:
        """This episode's frames, dropouts (timeouts) and localisation error."""
        return self.stats.figures()

    def close(self) -> None:
        """Close the connection (also the shared one: the next perception reconnects)."""
        self.client.close()
        forget_client(self.client)


def wait_for_server(rc: RuntimePerceptionConfig) -> None:
    """Before a study with a ``mode: tcp`` detector: its ``vlink perceive`` answers within
    ``transport.connect_wait_s``, or a ConfigError says where none did (a study without
    its perception server would run every episode blind)."""
    tc = rc.transport
    if tc.connect_wait_s == 0:  # asked not to wait: a study may start before its server
        return
    client = shared_client(tc)
    hello = client.wait_greeted(tc.connect_wait_s)
    where = f"{tc.host}:{tc.port}"
    if hello is not None and hello.busy:
        raise ConfigError(
            f"the vlink perceive at {where} serves another controller (one study at a time): "
            "wait for it, or start another with `vlink perceive transport.port=PORT`"
        )
    if hello is None and client.connected:  # a listener that accepted and never greeted
        why = f" ({client.last_error})" if client.last_error else ""
        raise ConfigError(
            f"the server at {where} is not a vlink perceive of this version: it did not greet "
            f"within {tc.connect_wait_s:g} s{why}"
        )
    if hello is None:
        raise ConfigError(
            f"no vlink perceive answered at {where} within {tc.connect_wait_s:g} s: "
            f"start `vlink perceive transport.port={tc.port}` first (or raise "
            "perception.detector.transport.connect_wait_s)"
        )
