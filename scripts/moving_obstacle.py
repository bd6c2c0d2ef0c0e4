"""A moving ball with the detector in the loop: static against constant-velocity tracking.

    .venv/bin/python scripts/moving_obstacle.py --out runs/moving [--episodes 20]
        [--speeds 0,0.1,0.2,0.4] [--seed 0] [--workers 2]

For each obstacle speed (``scene.obstacle_speed``: a horizontal drift in a random direction,
m/s) and each tracker motion model (``perception.detector.tracking.motion``), runs
``vlink run --perception detector`` (direct operator, avoidance on, the shipped model) on
the same scenes and prints one row per run from its summary.json: collisions, the closest
link-ball and tool-centre distances, the tracked obstacle's mean error against the true
centre at each frame with the ball's centre in the image [mm], the frames per episode
without an estimate, and those with the ball out of the image (not scored). The oracle
(the true ball, no delay) is the reference row of each speed. An experiment for
docs/runtime.md ("Gating and tracking"); each ``vlink run`` folder stays under ``--out``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from vlink.cli import main as vlink
from vlink.errors import ConfigError, run_script

MOTIONS = ("static", "constant_velocity")


def parse_speeds(text: str) -> list[float]:
    """An argparse type: ``"0,0.2"`` -> [0.0, 0.2], each in [0, 1] m/s."""
    try:
        speeds = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give comma-separated numbers") from None
    if not all(0 <= v <= 1 for v in speeds):
        raise argparse.ArgumentTypeError(f"{text!r}: every speed must lie in [0, 1] m/s")
    return speeds


def run_one(out: Path, args: argparse.Namespace, speed: float, motion: str | None) -> dict:
    """One ``vlink run`` (``motion`` None: the oracle); its condition's summary row."""
    argv = [
        "run", "--out", str(out), "--episodes", str(args.episodes), "--seed", str(args.seed),
        "--workers", str(args.workers), f"scene.obstacle_speed={speed}",
    ]  # fmt: skip
    if motion is not None:
        argv += ["--perception", "detector", f"perception.detector.tracking.motion={motion}"]
    if vlink(argv) != 0:
        raise ConfigError(f"vlink {' '.join(argv)} failed (its error is printed above)")
    return json.loads((out / "summary.json").read_text())["conditions"][0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="folder of the vlink run outputs")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--speeds", default="0,0.1,0.2,0.4", type=parse_speeds)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    root = Path(args.out)
    rows = []
    for speed in args.speeds:
        for motion in (None, *MOTIONS):
            name = f"v{speed:g}_{motion or 'oracle'}"
            rows.append((speed, motion or "oracle", run_one(root / name, args, speed, motion)))
    print(f"\n{args.episodes} episodes a row, seed {args.seed}, direct operator, avoidance on")
    print(
        "| speed [m/s] | perception | collisions | closest link-ball [cm] | closest tool-centre "
        "[cm] | tracking error in view [mm] | frames without an estimate / episode "
        "| frames out of view / episode |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for speed, name, r in rows:
        err, miss = r.get("perception_error_mean_mm"), r.get("perception_missed_per_episode")
        gone = r.get("perception_out_of_view_per_episode")
        err_s, miss_s, gone_s = ("" if x is None else f"{x:.1f}" for x in (err, miss, gone))
        print(f"| {speed:g} | {name} | {r['collisions']}/{r['episodes']} "
              f"| {100 * r['min_link_obstacle_m']:.1f} | {100 * r['min_tool_obstacle_m']:.1f} "
              f"| {err_s} | {miss_s} | {gone_s} |")  # fmt: skip


if __name__ == "__main__":
    run_script(main)
