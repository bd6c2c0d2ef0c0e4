"""The experiment with the deployed detector in the loop, beside the oracle, on the same scenes.

Conditions: each operator with the avoidance, perceived by the detector (the expensive
part: a rendered, detected, localised Kinect frame every 1/30 s); the same conditions with
the oracle perception (the true ball), for reference; each operator without the avoidance.
Without the avoidance the controller never consults the perception (eq. (1) only), so
those episodes are run once, with the oracle, and serve as the baseline of both.

Episode ``i`` draws its scene and operator noise from the same streams in every condition
(:func:`vlink.study.experiment.episode_rng`), so the with/without pairs and the
detector/oracle pairs are the same scenes. Outputs in ``out/``: ``detector/`` and
``oracle/`` (each a :func:`vlink.study.study.run_study` folder), ``report.md`` +
``summary.json`` of the combined comparison, and ``timing.json``, the wall time of each
study [s] (the one figure that differs between runs, kept out of summary.json). A shard
(``shard=(i, n)``) writes its two study folders only; ``vlink merge`` writes the rest.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass
from pathlib import Path

from vlink.io import ensure_writable_dir, write_json, write_text
from vlink.jobs import check_job_output
from vlink.study.config import TeleopConfig
from vlink.study.experiment import Condition, relative_change
from vlink.study.preflight import check_study_perception
from vlink.study.scaling import Backend
from vlink.study.study import StudyResult, default_workers, run_study

OPERATORS = ("direct", "careful")


@dataclass
class DetectorStudy:
    """The two studies, the combined rows and changes, and the files written."""

    detector: StudyResult
    oracle: StudyResult
    changes: list[dict]
    report: str
    outputs: dict[str, Path]
    wall_s: dict[str, float]


def run_detector_study(
    cfg: TeleopConfig,
    out: str | Path,
    title: str,
    show_progress: bool = True,
    *,
    shard: tuple[int, int] = (0, 1),
    backend: Backend = "local",
    address: str | None = None,
) -> DetectorStudy:
    """Run both studies on ``cfg.episodes`` scenes and write the comparison (module docstring);
    ``shard``, ``backend``, ``address``: :func:`vlink.study.study.run_study`'s."""
    check_study_perception(cfg.model_copy(update={"perception_kind": "detector"}))
    check_job_output(out, TeleopConfig)  # before the folder is made (inside a split, say)
    out = ensure_writable_dir(out)
    with_ = [Condition(o, True) for o in OPERATORS]
    every = [Condition(o, a) for o in OPERATORS for a in (True, False)]
    det_cfg = cfg.model_copy(update={"perception_kind": "detector"})
    ora_cfg = cfg.model_copy(update={"perception_kind": "oracle"})
    kw = {"shard": shard, "backend": backend, "address": address}
    with contextlib.ExitStack() as session:
        if backend == "ray":  # one Ray session for both studies
            from vlink.study.ray_pool import ray_session

            session.enter_context(ray_session(cfg.workers or default_workers(), address))
        t0 = time.perf_counter()
        det = run_study(det_cfg, with_, out / "detector", f"{title}: detector", show_progress,
                        **kw)  # fmt: skip
        t1 = time.perf_counter()
        ora = run_study(ora_cfg, every, out / "oracle", f"{title}: oracle", show_progress, **kw)
        t2 = time.perf_counter()
    wall = {"detector": t1 - t0, "oracle": t2 - t1}
    if shard[1] > 1:
        outputs = {f"{k} {n}": v for k, r in (("detector", det), ("oracle", ora))
                   for n, v in r.outputs.items()}  # fmt: skip
        outputs["timing"] = out / "timing.json"
        write_json(outputs["timing"], {"wall_s": wall})
        return DetectorStudy(det, ora, [], "", outputs, wall)
    return write_comparison(det, ora, cfg.seed, out, title, {"wall_s": wall})


def write_comparison(
    det: StudyResult, ora: StudyResult, seed: int, out: Path, title: str, timing: dict
) -> DetectorStudy:
    """Write the combined report.md and summary.json of the two studies, and ``timing``
    (``wall_s``: per study, or per shard for a merge) as timing.json."""
    baseline = [e for e in ora.episodes if not e.avoidance]
    changes = []
    for op in OPERATORS:
        for name, eps in (("detector", det.episodes), ("oracle", ora.episodes)):
            mine = [e for e in eps if e.avoidance] + baseline
            c = relative_change(mine, Condition(op, True), Condition(op, False), seed)
            changes.append(c | {"perception": name})
    report = combined_report(det, ora, changes, title)
    outputs = {"report": out / "report.md", "summary": out / "summary.json",
               "timing": out / "timing.json"}  # fmt: skip
    write_text(outputs["report"], report)
    write_json(outputs["timing"], timing)
    write_json(
        outputs["summary"],
        {
            "detector_conditions": det.rows,
            "oracle_conditions": ora.rows,
            "relative_change": changes,
            "detector_frames_per_episode_note": "30 Hz over each episode's duration",
            "perception_error_note": "mean distance of each true obstacle to the nearest "
            "estimate of each frame (world frame, mm), over the frames with its centre in "
            "the image; missed: such frames without an estimate; out of view: the others",
        },
    )
    for k, v in det.outputs.items():
        outputs[f"detector {k}"] = v
    for k, v in ora.outputs.items():
        outputs[f"oracle {k}"] = v
    return DetectorStudy(det, ora, changes, report, outputs, timing.get("wall_s", {}))


def combined_report(det: StudyResult, ora: StudyResult, changes: list[dict], title: str) -> str:
    """One Markdown table: detector vs oracle with the avoidance, and the baseline without."""

    def ci(v: tuple) -> str:
        return "n/a" if v[0] is None else f"[{v[0]:.3g}, {v[1]:.3g}]"

    def row(r: dict, perception: str) -> str:
        t = r["completion_time_mean_s"]
        ts = "n/a" if t is None else f"{t:.2f} {ci(r['completion_time_ci95_s'])}"
        lo, hi = (100 * x for x in r["success_ci95"])
        return (
            f"| {r['condition']} | {perception} | {r['episodes']} | "
            f"{100 * r['success_rate']:.1f} % [{lo:.3g}, {hi:.3g}] | {r['collisions']} | {ts} | "
            f"{r['min_link_obstacle_m']:.4f} |"
        )

    lines = [
        f"# {title}",
        "",
        "| condition | perception | episodes | success (95 % CI) | collisions | "
        "completion time [s] mean (95 % CI) | min link-ball [m] |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in det.rows:
        lines.append(row(r, "detector (ONNX)"))
    for r in ora.rows:
        lines.append(row(r, "oracle" if r["avoidance"] else "not consulted"))
    lines += [
        "",
        "| operator | perception | paired episodes | completion time with vs without (95 % CI) |",
        "|---|---|---|---|",
    ]
    for c in changes:
        rc = c["relative_change"]
        txt = "n/a" if rc is None else f"{100 * rc:+.2f} % {ci(tuple(100 * x for x in c['ci95']))}"
        op = c["with"].split("/")[0]
        lines.append(f"| {op} | {c['perception']} | {c['paired_episodes']} | {txt} |")
    lines += [
        "",
        "| condition | Kinect frames / episode | dropouts / episode | localisation error [mm] "
        "| frames without an estimate / episode |",
        "|---|---|---|---|---|",
    ]
    for r in det.rows:
        err = r.get("perception_error_mean_mm")
        lines.append(
            f"| {r['condition']} | {r.get('perception_frames_per_episode', 0):.1f} | "
            f"{r.get('perception_dropouts_per_episode', 0):.1f} | "
            f"{'n/a' if err is None else f'{err:.1f}'} | "
            f"{r.get('perception_missed_per_episode', 0):.1f} |"
        )
    lines += [
        "",
        "Without the avoidance the controller runs eq. (1) only and never reads the "
        "perception: those episodes are the baseline of both perceptions.",
    ]
    return "\n".join(lines) + "\n"
