"""Dataset files on disk: per-frame files, resume, and assembly of each split's COCO file.

Layout (docs/design.md, "Dataset on disk"), plus the per-frame label files that make runs
resumable and shardable::

    OUT/config.yaml              the resolved SynthConfig (a run into OUT must match it)
    OUT/dataset.yaml             provenance, written once every split is assembled
    OUT/<split>/rgb/NNNNNN.png, depth/NNNNNN.png
    OUT/<split>/labels/NNNNNN.json   the frame's COCO image entry + annotations, written LAST
    OUT/<split>/annotations.json     assembled from labels/ when all its frames exist

A frame is finished when its label file exists: the PNGs are written before it and every
write is atomic (:mod:`vlink.io`), so a killed run leaves at worst ``.tmp-*`` files and
frames without a label file. The next run redoes those frames, removing their ``.tmp-*``
files first (:func:`remove_tmp_of`), and removes any other once it is :data:`STALE_TMP_S`
old (a younger one may be another shard's, writing into the same folder now). The frame files are
renamed into place without a per-file fsync (three fsyncs a frame cost more than the PNG
encoding); a run flushes them all with one ``os.sync()`` when its frames are made, before it
writes the (fsync'd) split files. A killed process loses nothing. A power cut during a run
can leave a frame whose label file survived but whose PNG did not: resuming trusts the
label file, so after one, delete the ``labels/`` files written in the run's last minutes
(or make the dataset again) before resuming.

Frame index -> split is a pure function of the config: the splits are contiguous blocks of
``split_counts(frames, splits)`` frames (train, then val, then test), so any worker or shard
agrees on where frame ``i`` goes and what its file is called.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

import vlink
from vlink.data.config import SPLITS, SynthConfig
from vlink.data.dataset import (
    ANNOTATION_KEYS,
    IMAGE_KEYS,
    check_split_schema,
    write_depth_png,
    write_rgb_png,
)
from vlink.errors import DataError, InputError
from vlink.io import (
    TMP_PREFIX,
    create_text,
    ensure_writable_dir,
    remove_stale_tmp,
    split_holding,
    write_json,
    write_text,
)

DEPTH_SCALE = 0.001


#: seconds after which a ``.tmp-*`` file counts as a killed run's leftover (a frame's PNG is
#: written in well under a second; shards may share the folder)
STALE_TMP_S = 600.0


def split_counts(cfg: SynthConfig) -> dict[str, int]:
    """Frames per split: ``frames`` shared by the proportions, largest remainder first."""
    props = [getattr(cfg.splits, s) for s in SPLITS]
    total = sum(props)
    exact = [cfg.frames * w / total for w in props]
    counts = [int(x) for x in exact]
    order = sorted(range(len(SPLITS)), key=lambda i: (-(exact[i] - counts[i]), i))
    for i in order[: cfg.frames - sum(counts)]:
        counts[i] += 1
    return dict(zip(SPLITS, counts, strict=True))


def split_of(index: int, cfg: SynthConfig) -> tuple[str, int]:
    """``(split, local index)`` of global frame ``index`` (0 <= index < frames)."""
    if not 0 <= index < cfg.frames:
        raise InputError(f"frame index {index} outside 0..{cfg.frames - 1}")
    start = 0
    for split, n in split_counts(cfg).items():
        if index < start + n:
            return split, index - start
        start += n
    raise AssertionError("unreachable")


def frame_name(local: int) -> str:
    return f"{local:06d}"


def label_path(out: Path, split: str, local: int) -> Path:
    return out / split / "labels" / f"{frame_name(local)}.json"


def is_finished(out: Path, split: str, local: int) -> bool:
    return label_path(out, split, local).is_file()


def prepare_output(out: Path, cfg: SynthConfig) -> None:
    """Create OUT, remove ``.tmp-*`` leftovers, and pin OUT to this config.

    Raises :class:`DataError` when OUT is unwritable, lies in a dataset split or holds frames
    of another config.
    """
    if (split := split_holding(out)) is not None:
        raise DataError(
            f"--out {str(out)!r} is in the dataset split {str(split)!r}: a dataset there would "
            "mix its folders with the split's frames; give a new folder"
        )
    ensure_writable_dir(out)
    cfg_path = out / "config.yaml"
    text = cfg.to_yaml()
    # made only where none is there, in one step: two runs of other configs started together
    # into a new folder had both written it, and mixed their frames under one of them
    if not create_text(cfg_path, text) and cfg_path.read_text(encoding="utf-8") != text:
        why = config_mismatch(cfg_path, cfg)
        if why:
            raise DataError(f"{str(out)!r} {why}")
    for folder in [out, *(out / s / sub for s in SPLITS for sub in ("rgb", "depth", "labels"))]:
        ensure_writable_dir(folder)
        remove_stale_tmp(folder, STALE_TMP_S)


def config_mismatch(cfg_path: Path, cfg: SynthConfig) -> str:
    """Why the dataset config at ``cfg_path`` is not ``cfg`` ("" where it is, written another
    way: comments, key order, a key left to its default): the keys whose validated values
    differ (up to three, with both values), or that it is no dataset config at all."""
    try:
        there = SynthConfig.model_validate(yaml.safe_load(cfg_path.read_text(encoding="utf-8")))
    except (yaml.YAMLError, UnicodeDecodeError, ValidationError):
        return (
            "holds a config.yaml that is not a vlink synth dataset's (another job's output "
            "folder?): use a new --out folder"
        )
    if there == cfg:
        return ""

    def flat(d: object, prefix: str = "") -> dict[str, object]:
        if not isinstance(d, dict):
            return {prefix: d}
        out: dict[str, object] = {}
        for k, v in d.items():
            out.update(flat(v, f"{prefix}.{k}" if prefix else str(k)))
        return out

    a, b = flat(there.model_dump(mode="json")), flat(cfg.model_dump(mode="json"))
    diff = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    shown = "; ".join(f"{k}: {a[k]!r} there, {b[k]!r} now" for k in diff[:3])
    more = f" and {len(diff) - 3} more" if len(diff) > 3 else ""
    return (
        f"holds a dataset made with another config ({shown}{more}; see its config.yaml): "
        "use a new --out folder or the same config and seed"
    )


def remove_tmp_of(out: Path, cfg: SynthConfig, frames: Sequence[int]) -> None:
    """Delete the ``.tmp-*`` files of ``frames`` (global indices this run is about to make),
    whatever their age: only the shard that owns a frame writes it, so none of them is
    another process's. One listing per folder."""
    names: dict[str, set[str]] = {s: set() for s in SPLITS}
    for k in frames:
        split, local = split_of(k, cfg)
        names[split].add(frame_name(local))
    for split, mine in names.items():
        for sub in ("rgb", "depth", "labels") if mine else ():
            for tmp in (out / split / sub).glob(TMP_PREFIX + "*"):
                # .tmp-<frame>.<ext>.<random>
                if tmp.name[len(TMP_PREFIX) :].split(".", 1)[0] in mine:
                    tmp.unlink(missing_ok=True)


def write_frame(
    out: Path,
    split: str,
    local: int,
    rgb,
    depth_m,
    image: dict[str, Any],
    annotations: list[dict[str, Any]],
) -> None:
    """Write one frame: colour, depth, then (last) its label file; atomic, not fsync'd."""
    name = frame_name(local)
    write_rgb_png(out / split / "rgb" / f"{name}.png", rgb, durable=False)
    write_depth_png(out / split / "depth" / f"{name}.png", depth_m, DEPTH_SCALE, durable=False)
    labels = {"image": image, "annotations": annotations}
    write_json(label_path(out, split, local), labels, durable=False)


def missing_frames(out: Path, cfg: SynthConfig, split: str) -> list[int]:
    n = split_counts(cfg)[split]
    return [i for i in range(n) if not is_finished(out, split, i)]


def _is_frame_labels(rec: object) -> bool:
    """Whether a parsed label file holds what ``assemble_split`` reads: an image entry with
    the keys a split needs and annotations with theirs (the ids are the assembler's)."""
    if not (isinstance(rec, dict) and isinstance(rec.get("image"), dict)):
        return False
    anns = rec.get("annotations")
    ann_keys = [k for k in ANNOTATION_KEYS if k not in ("id", "image_id")]
    return (
        all(k in rec["image"] for k in IMAGE_KEYS)
        and isinstance(anns, list)
        and all(isinstance(a, dict) and all(k in a for k in ann_keys) for a in anns)
    )


def assemble_split(out: Path, cfg: SynthConfig, split: str) -> dict[str, int]:
    """Write ``<split>/annotations.json`` from the label files; return image/annotation counts.

    Annotation ids run from 1 in (image, label) order, so the file's bytes depend only on the
    frames, not on which worker or shard made them.
    """
    missing = missing_frames(out, cfg, split)
    if missing:
        raise DataError(
            f"{split}: {len(missing)} frame(s) missing (first: {frame_name(missing[0])}); "
            "run the remaining shards (or the same command again) before merging"
        )
    images, anns = [], []
    renderers: set[str] = set()
    remake = "delete it and run the same command again to make that frame anew"
    for local in range(split_counts(cfg)[split]):
        path = label_path(out, split, local)
        try:
            rec = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise DataError(f"corrupt label file {str(path)!r} ({e}): {remake}") from None
        if not _is_frame_labels(rec):
            raise DataError(f"label file {str(path)!r} is not a frame's labels: {remake}")
        images.append(rec["image"])
        renderers.add(rec["image"].get("renderer", "unknown"))
        for a in rec["annotations"]:
            anns.append({"id": len(anns) + 1, "image_id": rec["image"]["id"], **a})
    categories = [
        {"id": i + 1, "name": c.name, "supercategory": "ball"} for i, c in enumerate(cfg.classes)
    ]
    coco = {
        "info": {"description": f"vlink synthetic Kinect v2 balls, {split}", "version": "1"},
        "licenses": [],
        "categories": categories,
        "images": images,
        "annotations": anns,
    }
    check_split_schema(coco, out / split / "annotations.json")  # what DatasetSplit will read
    write_json(out / split / "annotations.json", coco, indent=None)
    return {"images": len(images), "annotations": len(anns), "renderers": sorted(renderers)}


def write_dataset_yaml(out: Path, cfg: SynthConfig, stats: dict[str, dict[str, Any]]) -> Path:
    """Provenance: vlink version, seed, counts per split, renderer(s), the full config."""
    renderers = sorted({r for s in stats.values() for r in s["renderers"]})
    doc = {
        "vlink_version": vlink.__version__,
        "seed": cfg.seed,
        "frames": cfg.frames,
        "renderer": renderers[0] if len(renderers) == 1 else renderers,
        "depth_scale": DEPTH_SCALE,
        "classes": cfg.class_names,
        "counts": {
            s: {"images": v["images"], "annotations": v["annotations"]} for s, v in stats.items()
        },
        "config": cfg.model_dump(mode="json"),
    }
    path = out / "dataset.yaml"
    write_text(path, yaml.safe_dump(doc, sort_keys=False))
    return path


def read_dataset_config(out: str | os.PathLike[str]) -> SynthConfig:
    """The SynthConfig a dataset folder was made with (from its config.yaml)."""
    from vlink.config import load_config
    from vlink.jobs import check_job_output

    path = Path(out) / "config.yaml"
    if not path.is_file():
        raise DataError(f"{str(out)!r} is not a vlink synth output folder: no config.yaml")
    check_job_output(out, SynthConfig)  # another job's folder: one line, not its keys
    return load_config(SynthConfig, path)
