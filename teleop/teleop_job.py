"""vlink teleop: a live session in the browser, a person's device driving the simulated iiwa.

    vlink teleop
    vlink teleop --device gamepad --out runs/pad
    vlink teleop --device spacemouse --perception detector --out runs/sm
    vlink teleop --device forcedimension device.mode=position --out runs/omega
    vlink teleop --no-avoidance --scenes my_scenes.yaml --out runs/off
    vlink teleop --record runs/rec --perception detector server.port=0
    vlink teleop --viewer rerun:runs/teleop/session.rrd

Open the printed address (127.0.0.1 only) in a browser: the first tab controls, later tabs
watch. Start (Enter), drive to the goal ball, Reset for the next trial; Ctrl-C ends the
session. Each trial is appended at once to OUT/trials.csv and OUT/summary.json (the
fields of a study's episodes); ``--record DIR`` also writes a LeRobotDataset (the
Kinect frames at the screen rate, joints, twist, command, force); ``--viewer rerun``
streams the session to a rerun viewer (``rerun:FILE.rrd``: to a file;
:mod:`vlink.teleop.live_view`). The world, controller
and perception are the study's (``sim.*`` keys); docs/teleop.md.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

from vlink.jobs import job_parser, print_summary, resolve_config
from vlink.runtime.viewer import FLAG_HELP, ViewerSpec, parse_viewer
from vlink.teleop.config import SessionConfig

DEFAULT_CONFIG = "configs/teleop/session.yaml"


def run(
    cfg: SessionConfig,
    out: str | Path,
    duration_s: float | None = None,
    record: str | Path | None = None,
    viewer: ViewerSpec | None = None,
) -> dict:
    """Serve one session until Ctrl-C (or ``duration_s``); its outputs and headline.
    ``record``: also a LeRobotDataset of the trials there; ``viewer``: a rerun view."""
    import yaml

    from vlink.io import write_text
    from vlink.teleop.server import TeleopServer, reserve_port
    from vlink.teleop.session import Session

    sock = reserve_port(cfg.server.port)
    try:
        session = Session(cfg, out, record=record, viewer=viewer)
    except BaseException:
        sock.close()
        raise
    try:
        server = TeleopServer(session, cfg.server.port).start(sock)
    except BaseException:
        session.close()
        raise
    write_text(
        Path(out) / "config.yaml", yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)
    )
    print(f"vlink teleop: open {server.url} (device {cfg.device.type}, perception "
          f"{cfg.sim.perception_kind}, avoidance {'on' if cfg.avoidance else 'off'}); Ctrl-C ends",
          flush=True)  # fmt: skip
    t_end = None if duration_s is None else time.monotonic() + duration_s
    # Ctrl-C (or a SIGTERM) is how a session ends: the trial running is written, then the
    # summary
    old = signal.signal(signal.SIGTERM, _interrupt)
    try:
        while t_end is None or time.monotonic() < t_end:
            time.sleep(0.2)
    except KeyboardInterrupt:
        print("vlink teleop: ending the session", flush=True)
    finally:
        signal.signal(signal.SIGTERM, old)
        server.close()
        session.close()
    rows = session.records.rows if session.records else []
    outputs = {"trials": Path(out) / "trials.csv", "summary": Path(out) / "summary.json"}
    if session.recorder is not None:
        outputs["lerobot_dataset"] = f"{record} ({session.recorder.n_frames} frames)"
    if viewer is not None and viewer.path is not None and session.view is not None:
        if not session.view.failed:
            outputs["rerun recording"] = viewer.path
    return {
        "outputs": outputs,
        "headline": {
            "trials": len(rows),
            "reached the goal": sum(bool(r["success"]) for r in rows),
            "with a collision": sum(bool(r["collided"]) for r in rows),
            "loop ticks (overruns)": f"{session.steps} ({session.overruns})",
        },
    }


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    p = job_parser("teleop", __doc__, DEFAULT_CONFIG)
    p.add_argument("--device", choices=["keyboard", "gamepad", "spacemouse", "forcedimension"],
                   help="the master device")  # fmt: skip
    p.add_argument("--perception", choices=["oracle", "detector"], help="obstacle perception")
    p.add_argument("--no-avoidance", action="store_true", help="eq. (1) only, no virtual link")
    p.add_argument("--scenes", metavar="FILE", help="JSON or YAML scenes: one trial each, cycled")
    p.add_argument("--record", metavar="DIR", help="also write a LeRobotDataset of the trials")
    p.add_argument(
        "--out", default="runs/teleop", help="trials table and summary (default %(default)s)"
    )
    p.add_argument("--duration", type=float, help="end the session after this many seconds")
    p.add_argument("--viewer", metavar="rerun[:FILE.rrd]", help=FLAG_HELP)
    args = p.parse_args(argv)
    viewer = parse_viewer(args.viewer)  # before the session, not after it
    extra = []
    if args.device:
        extra.append(f"device.type={args.device}")
    if args.perception:
        extra.append(f"sim.perception_kind={args.perception}")
    if args.no_avoidance:
        extra.append("avoidance=false")
    cfg = resolve_config(SessionConfig, args, extra)
    if args.scenes:
        from vlink.study.scenes_file import with_scenes

        sim = with_scenes(cfg.sim, args.scenes)
        cfg = SessionConfig.model_validate({**cfg.model_dump(), "sim": sim.model_dump()})
    if args.record:
        from vlink.study.recorder import check_record_root

        check_record_root(args.record, args.out)  # before the session, not after it
    res = run(cfg, args.out, args.duration, args.record, viewer)
    print_summary("vlink teleop", res["outputs"], res["headline"])
    return 0
