"""``vlink synth``: synthesise a Kinect v2-style RGB-D dataset of ball scenes.

    vlink synth --out data/balls                         # default config, every core
    vlink synth --out /tmp/tiny --frames 20 --seed 3 noise.enabled=false
    vlink synth configs/data/kinect2_balls.yaml --out data/balls balls.count_max=3
    vlink synth --out shared/balls --shard 0/4           # on machine 0 of 4 (same --out)
    vlink synth --out data/balls --merge                 # assemble after copying shards in

Frame ``i`` of a dataset depends only on the config (seed included) and ``i``, so workers,
shards and resumed runs all produce the same bytes. Killing a run and starting it again
resumes: finished frames (those with a ``labels/NNNNNN.json``) are kept. Each split's
``annotations.json`` is assembled when all of its frames exist; ``dataset.yaml`` once every
split is complete. Python::

    from vlink.data.synth_job import run
    result = run(None, "/tmp/tiny", frames=8, seed=0, workers=1)   # default config
"""

from __future__ import annotations

import math
import os
import sys
import time
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from vlink.config import validate_config
from vlink.data.config import SPLITS, SynthConfig
from vlink.data.writer import (
    assemble_split,
    is_finished,
    missing_frames,
    prepare_output,
    read_dataset_config,
    remove_tmp_of,
    split_counts,
    split_of,
    write_dataset_yaml,
)
from vlink.errors import ConfigError, DataError, InputError
from vlink.jobs import job_parser, print_summary, resolve_config, worker_pool

DEFAULT_CONFIG = "configs/data/kinect2_balls.yaml"


@dataclass
class SynthResult:
    """What a run did: ``complete`` when every split is assembled and dataset.yaml written."""

    out: Path
    made: int
    skipped: int
    seconds: float
    renderer: str | None
    complete: bool
    counts: dict[str, dict[str, int]] = field(default_factory=dict)

    @property
    def fps(self) -> float:
        return self.made / self.seconds if self.seconds > 0 else 0.0


def parse_shard(text: str) -> tuple[int, int]:
    """``"i/n"`` -> (i, n) with 0 <= i < n."""
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise ConfigError(f"--shard must look like i/n (e.g. 0/4), got {text!r}") from None
    if not (n >= 1 and 0 <= i < n):
        raise ConfigError(f"--shard {text}: need 0 <= i < n")
    return i, n


def run(
    cfg: SynthConfig | None,
    out_dir: str | os.PathLike[str],
    *,
    frames: int | None = None,
    seed: int | None = None,
    workers: int | None = None,
    shard: tuple[int, int] = (0, 1),
    merge_only: bool = False,
    progress: bool = False,
) -> SynthResult:
    """Synthesise (or resume, or merge) the dataset of ``cfg`` into ``out_dir``.

    Args:
        cfg: the config (None: the defaults); ``frames`` / ``seed`` override its keys.
        workers: processes (None: every core; 1: in this process).
        shard: ``(i, n)``: make only frames with ``index % n == i``.
        merge_only: make nothing; assemble the splits from the frames present.
    """
    cfg = cfg or SynthConfig()
    update = {k: v for k, v in (("frames", frames), ("seed", seed)) if v is not None}
    if update:
        cfg = validate_config(SynthConfig, {**cfg.model_dump(), **update}, source="synth arguments")
    i_shard, n_shard = shard
    if not (n_shard >= 1 and 0 <= i_shard < n_shard):
        raise InputError(f"shard must be (i, n) with 0 <= i < n, got {shard}")
    if workers is not None and workers < 1:
        raise InputError(f"workers must be at least 1, got {workers}")
    out = Path(out_dir)
    prepare_output(out, cfg)
    todo = [] if merge_only else [
        k for k in range(i_shard, cfg.frames, n_shard) if not is_finished(out, *split_of(k, cfg))
    ]  # fmt: skip
    remove_tmp_of(out, cfg, todo)
    skipped = 0 if merge_only else len(range(i_shard, cfg.frames, n_shard)) - len(todo)
    n_workers = max(1, min(workers or os.cpu_count() or 1, len(todo) or 1))
    t0 = time.perf_counter()
    renderer = _make_frames(cfg, out, todo, n_workers, progress)
    seconds = time.perf_counter() - t0
    stats = {}
    for split in SPLITS:
        if merge_only or not missing_frames(out, cfg, split):
            stats[split] = assemble_split(out, cfg, split)  # --merge: missing frames are an error
    complete = len(stats) == len(SPLITS)
    if complete:
        write_dataset_yaml(out, cfg, stats)
        renderer = renderer or "/".join(sorted({r for s in stats.values() for r in s["renderers"]}))
    counts = {s: {"images": v["images"], "annotations": v["annotations"]} for s, v in stats.items()}
    return SynthResult(out, len(todo), skipped, seconds, renderer, complete, counts)


def _make_frames(
    cfg: SynthConfig, out: Path, todo: list[int], n_workers: int, progress: bool
) -> str | None:
    if not todo:
        return None
    from vlink.data.generate import FrameMaker, _init_worker, _work  # pybullet: after the config

    bar = tqdm(total=len(todo), unit="frame", disable=not progress, smoothing=0.1)
    renderers: set[str] = set()
    try:
        if n_workers == 1:
            maker = FrameMaker(cfg)
            try:
                for k in todo:
                    maker.write(out, k)
                    bar.update()
            finally:
                maker.close()
            renderers.add(maker.renderer)
        else:
            lp = max(1, (os.cpu_count() or 1) // n_workers)
            init = (cfg.model_dump_json(), str(out), lp)
            try:
                with worker_pool(n_workers, _init_worker, init) as pool:
                    for _, r, _ in pool.map(_work, todo, chunksize=1):
                        renderers.add(r)
                        bar.update()
            except BrokenProcessPool:
                raise DataError(
                    "synthesis worker processes died; from a script, put the call under "
                    "`if __name__ == '__main__':` or use workers=1 (finished frames are kept)"
                ) from None
    finally:
        bar.close()
    os.sync()  # the frame files are not fsync'd one by one (vlink.data.writer)
    return "/".join(sorted(renderers))


def weights_note(cfg: SynthConfig) -> str | None:
    """A line for split proportions that do not sum to 1 (None where they do).

    They are then taken as weights (``splits.test=1`` over the default 0.8 / 0.1 gives the test
    split 1 / 1.9 of the frames, not all of them), which is what the line says, with the counts.
    """
    props = {s: getattr(cfg.splits, s) for s in SPLITS}
    total = sum(props.values())
    if math.isclose(total, 1.0, rel_tol=1e-9):
        return None
    terms = " + ".join(f"{s} {v:g}" for s, v in props.items())
    counts = " / ".join(f"{n} {s}" for s, n in split_counts(cfg).items())
    return (
        f"splits {terms} = {total:g}, not 1: taken as weights, {counts} frames "
        "(to share them otherwise, give all three, summing to 1)"
    )


def main(argv: list[str] | None = None) -> int:
    p = job_parser("synth", __doc__, DEFAULT_CONFIG)
    p.add_argument("--out", required=True, help="output dataset folder")
    p.add_argument("--frames", type=int, help="total frames over all splits (key: frames)")
    p.add_argument("--seed", type=int, help="dataset seed (key: seed)")
    p.add_argument("--workers", type=int, help="worker processes (default: every core)")
    p.add_argument("--shard", default="0/1", help="i/n: make frames with index %% n == i")
    p.add_argument("--merge", action="store_true", help="only assemble the splits present")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    extra = [f"frames={args.frames}"] if args.frames is not None else []
    extra += [f"seed={args.seed}"] if args.seed is not None else []
    if args.merge:
        if args.rest or extra:
            raise ConfigError(
                "--merge takes the config from OUT/config.yaml: give no CONFIG, key=value, "
                "--frames or --seed"
            )
        cfg = read_dataset_config(args.out)
    else:
        cfg = resolve_config(SynthConfig, args, extra)
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {args.workers}")
    shard = parse_shard(args.shard)
    if note := weights_note(cfg):
        print(f"vlink synth: {note}", file=sys.stderr)
    res = run(
        cfg, args.out, workers=args.workers, shard=shard, merge_only=args.merge,
        progress=not args.quiet,
    )  # fmt: skip
    headline: dict[str, object] = {
        "frames made": res.made,
        "frames already there": res.skipped,
        "frames/s": round(res.fps, 2),
        "renderer": res.renderer or "-",
        "complete": res.complete,
    }
    for s, c in res.counts.items():
        headline[f"{s} images / balls"] = f"{c['images']} / {c['annotations']}"
    outputs = {"dataset": res.out}
    if res.complete:
        outputs["provenance"] = res.out / "dataset.yaml"
    else:
        outputs["note"] = "incomplete: run the other shards, then `vlink synth --out DIR --merge`"
    print_summary("vlink synth", outputs, headline)
    return 0
