"""A live session: a person's device drives the simulated iiwa through the shared
controller in real time, the trials are counted and written.

Threads and processes (2 cores): a trial runs in the study's loop,
:func:`vlink.study.loop.teleop_loop`, on the wall clock (:class:`vlink.study.loop.
WallClock`) at ``loop.rate_hz``, on its own thread: each tick reads the master, asks the
perception, steps the shared controller (:class:`~vlink.controller.shared.
SharedController`), renders eq. (6)'s force and commands the arm behind the Robot seam
(``robot.type``, from the study's robot registry: the kinematic iiwa; a real arm's driver
is one more entry);
``on_tick`` keeps the trial's figures (:class:`~vlink.teleop.trial.Trial`). A tick later than
``loop.stop_after_s``, a device fault, a bad twist or command is the loop's safe stop. The
Kinect and the screens render in worker processes (:mod:`vlink.teleop.vision`), paced by
:class:`~vlink.teleop.workers.WorkerLink` threads that read the loop's latest state; a rerun
view (``viewer``, :mod:`vlink.teleop.live_view`) reads it on a thread of its own.

States: ``idle`` (a trial is set up; the arm holds until Start), ``running`` (the timer
starts at the first motion), ``done`` (goal reached; Reset sets up the next trial),
``stopped`` (Stop pressed) and ``fault`` (the arm was stopped: a device fault or
disconnect, NaN or huge values, the detector process gone, a command that is not finite,
the loop unable to keep its rate; the message says which). Outside ``running`` the
arm gets zero velocity at every poll of the device. A trial that ends (success, stop,
fault, time limit) is appended to the records at once (:mod:`vlink.teleop.records`).
"""

from __future__ import annotations

import sys
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vlink.controller.kinematics import ArmModel
from vlink.controller.perception import ObstacleEstimate, WorldState
from vlink.controller.protocols import DeviceError
from vlink.controller.shared import SharedController
from vlink.data.workspace import BALL_COLORS
from vlink.study.loop import Tick, WallClock, teleop_loop
from vlink.study.scene import R_TOOL_DOWN, Scene, draw_scene, sample_scene
from vlink.study.sim import SimWorld
from vlink.teleop.config import SessionConfig
from vlink.teleop.devices import BrowserInput, make_master_device
from vlink.teleop.realtime import set_fifo
from vlink.teleop.records import TrialRecords
from vlink.teleop.trial import Trial
from vlink.teleop.vision import request

if TYPE_CHECKING:
    from vlink.runtime.viewer import ViewerSpec

#: how often the device is read between trials [s]
IDLE_POLL_S = 0.01


class LivePerception:
    """The detector's tracks as they come back from the ``kinect`` worker: the
    :class:`~vlink.controller.perception.ObstaclePerception` the loop asks.

    Each :meth:`reset` starts a new ``epoch``; the session's requests carry it and the
    worker's replies echo it. A reply of an older epoch (in flight across a reset: another
    trial's world, or the tracks the reset is about to drop) is ignored. ``delivered``
    turns True only with a reply whose tracker has seen ``confirm_hits`` frames since its
    reset: before that no track can be confirmed, and an empty list is no news, not free
    space (:func:`vlink.controller.perception.has_reported`).

    Args:
        confirm_hits: the tracker's hits to confirm a track
            (:class:`vlink.runtime.tracking.TrackingConfig`).
    """

    def __init__(self, confirm_hits: int = 1) -> None:
        self._lock = threading.Lock()
        self.confirm_hits = confirm_hits
        self.epoch = 0
        self.reset()

    def reset(self) -> None:
        with self._lock:
            self._current: list[ObstacleEstimate] = []
            self.delivered = False
            self.epoch += 1

    def update(self, obstacles: list, epoch: int, frames: int) -> bool:
        """Take a reply's ``obstacles`` if it is of this ``epoch``, the tracker having seen
        ``frames`` frames since its reset; whether it was taken."""
        from vlink.runtime.perception import to_estimates

        with self._lock:
            if epoch != self.epoch:
                return False
            if frames >= self.confirm_hits:
                self._current, self.delivered = to_estimates(obstacles), True
            return True

    def estimates(self, t: float, world: WorldState) -> list[ObstacleEstimate]:
        with self._lock:
            return self._current


class _WhileRunning:
    """The session's arm as the loop sees it: commands pass only while the session is
    ``running``. A fault from another thread (the tab closed, the detector gone) stops the
    arm under the session's lock; a command the loop had already computed is refused, not
    applied, and the refusal ends the loop with its safe stop."""

    def __init__(self, session: Session) -> None:
        self.session = session
        self.robot = session.robot

    def connect(self) -> None:
        self.robot.connect()

    def close(self) -> None:
        self.robot.close()

    @property
    def connected(self) -> bool:
        return self.robot.connected

    def read(self) -> Any:
        return self.robot.read()

    def stop(self) -> None:
        self.robot.stop()

    def command_velocity(self, qdot: np.ndarray, dt: float) -> None:
        with self.session._lock:
            if self.session.mode != "running":
                self.robot.stop()
                raise DeviceError(f"the session is {self.session.mode}: the arm holds")
            self.robot.command_velocity(qdot, dt)


def trial_scene(cfg: SessionConfig, rng: np.random.Generator, index: int, arm: ArmModel) -> Scene:
    """Trial ``index``'s scene: the scenes file's entry (cycled), else a drawn one whose goal
    is the schedule's (cycled) or a random one."""
    sim = cfg.sim
    if sim.scenes:
        return draw_scene(sim, rng, index % len(sim.scenes), arm)
    if cfg.trials.schedule and sim.scene.kind == "paper":
        name = cfg.trials.schedule[index % len(cfg.trials.schedule)]
        one = sim.scene.model_copy(update={"goals": {name: sim.scene.goals[name]}})
        sc = sample_scene(one, rng, index)
        full = sample_scene(sim.scene, np.random.default_rng(0), index)  # the other balls
        return Scene(sc.start, sc.goal, name, sc.obstacles, full.others, index)
    return draw_scene(sim, rng, index, arm)


class Session:
    """One live session (module docstring).

    Args:
        cfg: the session's config.
        out: folder of the trials table and summary (None: nothing written).
        inbox: the browser's input (the server writes it); a new one by default.
        workers: start the rendering workers (a test of the loop alone may not).
        record: a LeRobotDataset folder (new or empty) for the trials' Kinect frames
            (:mod:`vlink.teleop.recording`; needs the workers).
        viewer: a rerun view of the session (:mod:`vlink.teleop.live_view`; None: none).
    """

    def __init__(
        self,
        cfg: SessionConfig,
        out: str | Path | None = None,
        inbox: BrowserInput | None = None,
        workers: bool = True,
        record: str | Path | None = None,
        viewer: ViewerSpec | None = None,
    ) -> None:
        self.t0 = time.perf_counter()
        self.cfg = cfg
        sim = cfg.sim
        self.dt = 1.0 / cfg.loop.rate_hz
        self.inbox = inbox or BrowserInput()
        self.arm = ArmModel(tool_offset=sim.arm.tool_offset)
        self.world = SimWorld(sim.arm.tool_offset, sim.arm.tool_radius_m)
        self.rng = np.random.default_rng(cfg.trials.seed)
        self.master = make_master_device(cfg.device, self.inbox, self.dt)
        self.master.connect()
        self.clock = WallClock(spin_s=cfg.loop.spin_s)
        self.records = (
            TrialRecords(out, {"device": cfg.device.type, "avoidance": cfg.avoidance,
                               "perception": sim.perception_kind})
            if out is not None else None
        )  # fmt: skip
        if sim.perception_kind == "detector":
            from vlink.runtime.config import runtime_config

            hits = runtime_config(sim.perception).tracking.confirm_hits
            self.perception: Any = LivePerception(hits)
        else:
            from vlink.study.perception import make_perception

            self.perception = make_perception("oracle", sim.perception, self.rng)
        self.ctl = SharedController(self.arm, sim.controller, sim.feedback, cfg.avoidance)
        self.recorder = None
        if record is not None:
            from vlink.teleop.recording import LiveRecorder

            W, H = self._kinect_frame_size()
            self.recorder = LiveRecorder(record, (H, W), round(self._kinect_rate()))
        self._lock = threading.RLock()
        self.on_screen: Callable[[int, int, float, bytes], None] | None = None
        self.mode = "idle"
        self.message = ""
        self.orbit = (0.6, 0.5, 2.2)
        self.experimenter = cfg.experimenter_view
        #: ticks run, ticks that started late (the loop's overruns, counted per trial) and
        #: ticks that ended after the next one's time (live), lateness of each tick's start [s]
        self.steps = self.overruns = self.ticks_late = 0
        self.lateness_s: list[float] = []
        self.kinect_s: list[float] = []
        #: the workers' per-frame costs [s] by part (render, detect, hand_eye, ...)
        self.timings: dict[str, list[float]] = {}
        self.input_seq = 0
        self._next_index = len(self.records.rows) if self.records else 0
        self._reset_pending = True
        self._last: dict[str, Any] = {}
        self._device_ok = False
        self._new_trial()
        # the interpreter hands its lock on every 0.5 ms, not 5: the loop's deadlines are 2 ms
        sys.setswitchinterval(5e-4)
        self._stop = threading.Event()
        self.links: dict[str, Any] = {}
        self.view = None
        if viewer is not None:
            from vlink.teleop.live_view import LiveView

            W, H = self._kinect_frame_size()
            sw, sh = cfg.screens.kinect_size
            self.view = LiveView(viewer, self._view_sample, cfg.screens.viewer_rate_hz,
                                 self.arm, (sw / W, sh / H), self.t0,
                                 max(cfg.loop.realtime_priority - 1, 0))  # fmt: skip
        if workers:
            self._start_workers()
        self._thread = threading.Thread(target=self._loop, name="vlink-teleop-loop", daemon=True)
        self._thread.start()

    # -- trials ---------------------------------------------------------------------------
    def _new_trial(self) -> None:
        sim = self.cfg.sim
        index = self._next_index
        self.scene = trial_scene(self.cfg, self.rng, index, self.arm)
        q = self.arm.solve_ik(self.scene.start, R_TOOL_DOWN)
        if not hasattr(self, "robot"):
            from vlink.study.registry import ROBOTS

            self.robot = ROBOTS.make(self.cfg.robot, self.arm, q)
        self.robot.reset(q)  # the simulated arm is put at the start (a real one: driven there)
        self.ctl.reset(q, R_TOOL_DOWN)
        self.perception.reset()
        self.world.set_obstacles(self.scene.obstacles)
        self.world.set_q(q)
        self.trial = Trial(
            self.scene, index, self.cfg.avoidance, sim.perception_kind, self.cfg.trials.seed,
            sim.episode.goal_tolerance_m, self.cfg.trials.motion_mps, sim.controller.threshold_m,
        )  # fmt: skip
        self._reset_pending = True
        p, R = self.arm.tool_pose(q)
        self._last = {"q": q, "p": p, "R": R, "res": None, "t": 0.0}

    def _finish(self, outcome: str | None = None, note: str = "") -> None:
        """End the running trial (its outcome set by the loop, or ``outcome``) and write it."""
        if outcome is not None:
            self.trial.stop(outcome, note)
        if self.records is not None and self.trial.outcome != "running":
            self.records.append(self.trial.result(), {"device": self.cfg.device.type})
        if self.recorder is not None:
            self.recorder.end_trial()
        self._next_index = self.trial.index + 1

    def command(self, name: str) -> None:
        """``start``, ``stop`` or ``reset`` (the page's buttons, the device's buttons)."""
        with self._lock:
            if name == "start" and self.mode == "idle" and self._device_ok:
                self.mode, self.message = "running", ""
                # nothing a step of the last trial left behind (chains, last-good estimates)
                # carries into this one: the controller starts afresh from the arm's joints
                self.ctl.reset(self.robot.read().q, R_TOOL_DOWN)
                self.perception.reset()  # the trial's clock starts at 0 with the loop
                self._reset_pending = True
            elif name == "stop" and self.mode == "running":
                self.robot.stop()
                self.mode, self.message = "stopped", "stopped by the operator"
                self._finish("stopped", "stopped by the operator")
            elif name == "reset":
                self.robot.stop()
                if self.mode == "running":
                    self._finish("stopped", "reset during the trial")
                self._new_trial()
                self.mode, self.message = "idle", ""
                try:  # a device back after a fault is taken up again
                    if not self.master.connected:
                        self.master.connect()
                except DeviceError as e:
                    self.mode, self.message = "fault", str(e)

    def fault(self, why: str) -> None:
        """Stop the arm now and say why (any thread)."""
        with self._lock:
            self.robot.stop()
            with_trial = self.mode == "running"
            self.mode, self.message = "fault", why
            if with_trial:
                self._finish("fault", why)

    # -- the control loop -----------------------------------------------------------------
    def _loop(self) -> None:
        """The session's thread: a trial runs in :func:`~vlink.study.loop.teleop_loop`; between
        trials the device is polled (its start button, its faults) and the arm held."""
        set_fifo(self.cfg.loop.realtime_priority, "the control loop")
        while not self._stop.is_set():
            if self.mode == "running":
                try:
                    self._run_trial()
                except Exception as e:  # a bug: the loop stopped the arm; the page must say so
                    traceback.print_exc()
                    self.fault(f"internal error, the arm was stopped: {type(e).__name__}: {e}")
            else:
                self._idle_poll()
                self._stop.wait(IDLE_POLL_S)

    def _idle_poll(self) -> None:
        with self._lock:
            self.robot.stop()
            try:
                reading = self.master.read(self.clock.now())
            except DeviceError as e:
                if self.mode != "fault":
                    self.message = str(e)  # nothing moves: said, and Start waits for the device
                self._device_ok = False
                return
            if not self._device_ok and self.mode != "fault":
                self.message = ""
            self._device_ok = True
            self.input_seq = self.inbox.seq
            self.master.apply_force(np.zeros(3))
        if reading.start:
            self.command("start" if self.mode == "idle" else "reset")

    def _world(self, t: float, q: np.ndarray) -> WorldState:
        sc = self.scene
        return WorldState(t, q, sc.obstacles_at(t), sc.others)

    def _run_trial(self) -> None:
        loop = self.cfg.loop
        self.clock = WallClock(spin_s=loop.spin_s)  # the trial's t = 0
        report = teleop_loop(
            self.master, _WhileRunning(self), self.perception, self.ctl, self.clock, loop.rate_hz,
            world=self._world, on_tick=self._on_tick, max_lateness_s=loop.stop_after_s,
            keep_timing=True,
        )  # fmt: skip
        with self._lock:
            self.robot.stop()
            self.overruns += report.overruns
            self.lateness_s += report.lateness_s
            del self.lateness_s[:-100000]
            if report.stop_reason == "stop pressed":
                self.command("stop")
            elif report.stop_reason != "done" and self.mode == "running":
                why = report.stop_reason.removeprefix("device: ")
                self.fault(why if "stopped" in why else f"{why}: the arm was stopped")

    def _on_tick(self, tick: Tick) -> bool:
        """Book one tick of the running trial; True ends the loop (the trial is over, or
        the session left ``running``: stop, reset, a fault from another thread, close)."""
        with self._lock:
            if self.mode != "running" or self._stop.is_set():
                return True
            t = tick.t + self.dt
            res = tick.result
            self.steps += 1
            self.ticks_late += self.clock.now() - t > self.dt  # ended after the next tick's time
            self.input_seq = self.inbox.seq
            self.trial.step(self.world, t, self.dt, tick.q_next, tick.p_next, res, res.force)
            R = self.arm.tool_pose(tick.q_next)[1]
            ests = self.perception.estimates(tick.t, self._world(tick.t, tick.q))
            self._last = {"q": tick.q_next, "p": tick.p_next, "R": R, "res": res, "t": t,
                          "ests": ests, "wall_s": time.perf_counter()}  # fmt: skip
            if self.trial.outcome == "success":
                self.mode, self.message = "done", "goal reached: Reset for the next trial"
                self._finish()
                return True
            if t > self.cfg.sim.episode.time_limit_s:
                self.mode, self.message = "done", "time limit: Reset for the next trial"
                self._finish("timeout", "time limit")
                return True
            return False

    # -- what the page and the workers see ------------------------------------------------
    def balls(self, t: float) -> list[tuple[str, list[float], float]]:
        """Every ball at trial time ``t``: obstacles, then the goal and the other balls."""
        sc = self.scene
        out = [(b.class_name, b.center_world.tolist(), float(b.radius)) for b in sc.obstacles_at(t)]
        out += [(b.class_name, b.center_world.tolist(), float(b.radius)) for b in sc.others]
        if not sc.others:  # a scenes-file trial: show the goal as a red ball
            out.append(("red_ball", sc.goal.tolist(), self.cfg.sim.scene.goal_radius_m))
        return out

    def _request(self, role: str) -> dict | None:
        with self._lock:
            last, reset = self._last, self._reset_pending
            epoch = getattr(self.perception, "epoch", 0)
            if role == "kinect":
                self._reset_pending = False
            return request(
                self.steps, last["t"], last["q"], self.balls(last["t"]), last["p"], last["R"],
                input_seq=self.input_seq, orbit=self.orbit,
                experimenter=self.experimenter and self.cfg.experimenter_view,
                reset=reset and role == "kinect",
                record=self.recorder is not None and role == "kinect" and self.mode == "running",
                epoch=epoch,
            )  # fmt: skip

    def _view_sample(self) -> dict | None:
        """The tick booked last for the rerun view (None before the first tick of a trial)."""
        with self._lock:
            last = self._last
            if "wall_s" not in last:
                return None
            return {**last, "balls": self.balls(last["t"])}

    def _on_reply(self, reply: dict) -> None:
        if self.view is not None:
            self.view.kinect(reply)
        for name, sec in reply["timings"].items():  # the workers' own costs [s]
            if sec > 0:
                self.timings.setdefault(name, []).append(sec)
                del self.timings[name][:-4000]
        if "record" in reply and self.recorder is not None:
            with self._lock:
                last, running = dict(self._last), self.mode == "running"
                balls = [(b.center_world, b.radius) for b in self.scene.obstacles_at(last["t"])]
                task = f"reach the {self.scene.goal_name.replace('_', ' ')}"
            if running:
                self.recorder.add(reply["record"], last, balls, task)
        if "obstacles" in reply:
            self.kinect_s.append(sum(reply["timings"].values()))
            del self.kinect_s[:-2000]
            if isinstance(self.perception, LivePerception):
                self.perception.update(reply["obstacles"], reply["epoch"], reply["frames"])
        if self.on_screen is not None:
            for sid, data in reply["jpegs"].items():
                self.on_screen(sid, reply["input_seq"], reply["t"], data)

    def _on_dead(self, why: str) -> None:
        if self.cfg.sim.perception_kind == "detector" and "kinect" in why:
            why = why.replace("kinect", "detector") + ": the arm was stopped"
        self.fault(why)

    def _kinect_frame_size(self) -> tuple[int, int]:
        """The Kinect frame's (width, height) [px]: the detector's 512x424, else the screen's."""
        if self.cfg.sim.perception_kind == "detector":
            return 512, 424
        w, h = self.cfg.screens.kinect_size
        return int(w), int(h)

    def _kinect_rate(self) -> float:
        """The Kinect worker's rate [Hz]: the perception's with the detector, else the
        screens' (it only shows the view)."""
        sim = self.cfg.sim
        detector = sim.perception_kind == "detector"
        return sim.perception.rate_hz if detector else self.cfg.screens.rate_hz

    def _start_workers(self) -> None:
        from vlink.teleop.workers import WorkerLink

        js = self.cfg.model_dump_json()
        for role, hz in (("kinect", self._kinect_rate()), ("screens", self.cfg.screens.rate_hz)):
            self.links[role] = WorkerLink(
                role,
                js,
                hz,
                lambda r=role: self._request(r),
                self._on_reply,
                self._on_dead,
                timeout_s=self.cfg.screens.worker_timeout_s,
                priority=max(self.cfg.loop.realtime_priority - 1, 0),
            )

    def state(self) -> dict[str, Any]:
        """What the page shows (JSON-ready)."""
        with self._lock:
            last, tr, sc = self._last, self.trial, self.scene
            res = last.get("res")
            ests = last.get("ests") or []
            p = last["p"]
            dist, which = None, None
            for i, e in enumerate(ests):
                d = float(np.linalg.norm(p - e.center_world))
                if dist is None or d < dist:
                    dist, which = d, (e.track_id if e.track_id is not None else i)
            force = np.asarray(res.force if res is not None else np.zeros(3))
            goal_rgb = BALL_COLORS.get(sc.goal_name, BALL_COLORS["red_ball"])
            return {
                "mode": self.mode, "message": self.message,
                "device": self.cfg.device.type, "attached": self.inbox.attached,
                "avoidance": {
                    "enabled": self.cfg.avoidance,
                    "active": bool(res is not None and res.mode == "shared"),
                    "obstacle": which, "distance_m": dist,
                    "threshold_m": self.cfg.sim.controller.threshold_m,
                    "controller_mode": res.mode if res is not None else "held",
                },
                "force": force.tolist(), "force_n": float(np.linalg.norm(force)),
                "f_max_n": self.cfg.sim.feedback.f_max,
                "trial": {
                    "index": tr.index, "goal": sc.goal_name,
                    "goal_rgb": [int(255 * c) for c in goal_rgb],
                    "elapsed_s": tr.elapsed_s, "collisions": tr.collisions,
                    "outcome": tr.outcome, "started": tr.started_at is not None,
                },
                "tool": p.tolist(), "goal": sc.goal.tolist(),
                "obstacles": [b.center_world.tolist() for b in sc.obstacles],
                "loop": {"steps": self.steps, "overruns": self.overruns + self.ticks_late,
                         "rate_hz": self.cfg.loop.rate_hz},
                "perception": self.cfg.sim.perception_kind,
                "input_seq": self.input_seq,
                "experimenter_view": self.cfg.experimenter_view,
            }  # fmt: skip

    def close(self) -> None:
        """Stop the loop and the workers, the arm and the device; write a running trial."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2)
        with self._lock:
            self.robot.stop()
            if self.mode == "running":
                self._finish("stopped", "session closed")
                self.mode = "stopped"
        for link in self.links.values():
            link.close()
        if self.view is not None:
            self.view.close()
        if self.recorder is not None:
            self.recorder.close()
        self.master.close()
        self.robot.close()
        self.world.close()
