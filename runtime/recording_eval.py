"""A recording's localisation scored against its simulator truth, method by method.

For every frame of a source that knows the truth (``replay_lerobot``: the true obstacles
when the frame was taken, (N, 4) ``x y z radius`` [m, world]), the detector's boxes of the
obstacle classes are localised by each method in the recorded depth
(:func:`vlink.localizer.api.localize`), placed in the world with the frame's
``T_world_cam``, and compared with the nearest true centre:

    e = min_i || c_world - t_i ||   [m]      (a box with no estimate is a failure)

:func:`score_recording` gives, per method, the boxes, failures and the error's mean,
median, p95 and max [mm]. The tracked estimates of the whole pipeline are scored by
:func:`vlink.runtime.replay.perceive_source` (``vlink perceive`` on the recording).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vlink.localizer.api import localize
from vlink.localizer.types import to_world
from vlink.runtime.detector_perception import DetectorPerception
from vlink.runtime.sources import SourceUnavailable


def _stats(errors_m: list[float], failures: int) -> dict[str, float | int | None]:
    e = np.asarray(errors_m) * 1e3
    pick = (lambda f: float(f(e))) if e.size else (lambda f: None)
    return {
        "boxes": int(e.size) + failures,
        "failures": failures,
        "error_mm_mean": pick(np.mean),
        "error_mm_median": pick(np.median),
        "error_mm_p95": pick(lambda a: np.percentile(a, 95)),
        "error_mm_max": pick(np.max),
    }


def score_recording(
    perception: DetectorPerception, methods: Sequence[str], max_frames: int | None = None
) -> dict[str, dict[str, float | int | None]]:
    """Per method, the localisation of the obstacle boxes of every frame of
    ``perception.source`` against the truth (module docstring)."""
    source = perception.source
    errors: dict[str, list[float]] = {m: [] for m in methods}
    failures = dict.fromkeys(methods, 0)
    classes = perception.cfg.obstacle_classes
    frames = 0
    while max_frames is None or frames < max_frames:
        frame = source.read()
        if frame is None:
            break
        truth = getattr(source, "truth", None)
        if truth is None:
            raise SourceUnavailable(
                f"{type(source).__name__} knows no simulator truth: score a recording "
                "(replay_lerobot) made by vlink run --record"
            )
        frames += 1
        dets, _ = perception.pipeline.detect(frame)
        for d in (d for d in dets if d.class_name in classes):
            for m in methods:
                est = localize(frame.depth_m, d.box_xyxy, frame.K, method=m)
                if est is None or len(truth) == 0:
                    failures[m] += est is None
                    continue
                c = to_world(est, frame.T_world_cam).center
                errors[m].append(float(np.min(np.linalg.norm(truth[:, :3] - c, axis=1))))
    return {m: {"frames": frames, **_stats(errors[m], failures[m])} for m in methods}
