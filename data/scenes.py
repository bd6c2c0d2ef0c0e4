"""A record of which ``vlink synth`` scenes a model was trained on.

``vlink synth`` draws frame ``i`` of a dataset from ``default_rng([seed, i])``, so the pair
``(seed, frame_index)`` names a scene whatever folder, run or split it landed in (the same
scene where the datasets' configs agree, one drawn from the same random numbers where they
differ: either way not a held-out one). A model that records the pairs it trained on can
tell a user who scores it on those same scenes, for instance on the test split of a smaller
dataset of the same seed, whose frames lie in the larger one's training split. The record
is compact: per seed, the sorted half-open ranges ``[start, stop)`` of frame indices,

    {"0": [[0, 3200]], "2": [[0, 3200]]}

(JSON object keys are strings, so the seed is one too). It travels in the checkpoint and
in the ONNX metadata (``train_scenes``).
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Mapping, Sequence

import yaml

from vlink.data.dataset import DatasetSplit
from vlink.errors import DataError, InputError

#: ``{str(seed): [[start, stop], ...]}``, ranges sorted, disjoint and not touching
SceneRecord = dict[str, list[list[int]]]


def to_ranges(frames: Iterable[int]) -> list[list[int]]:
    """Sorted, merged half-open ranges covering ``frames``: [3, 4, 5, 9] -> [[3, 6], [9, 10]]."""
    out: list[list[int]] = []
    for f in sorted(set(frames)):
        if out and out[-1][1] == f:
            out[-1][1] = f + 1
        else:
            out.append([f, f + 1])
    return out


def record_of(pairs: Iterable[tuple[int, int]]) -> SceneRecord:
    """The record of ``(seed, frame_index)`` pairs."""
    by_seed: dict[int, list[int]] = {}
    for seed, frame in pairs:
        by_seed.setdefault(int(seed), []).append(int(frame))
    return {str(s): to_ranges(f) for s, f in sorted(by_seed.items())}


def count_in(record: Mapping[str, list[list[int]]], seed: int, frames: Iterable[int]) -> int:
    """How many of ``frames`` (of dataset seed ``seed``) the record holds."""
    ranges = record.get(str(seed), [])
    return sum(1 for f in frames if any(a <= f < b for a, b in ranges))


def check_record(obj: object) -> SceneRecord:
    """``obj`` as a record (a parsed JSON value); ValueError naming what is wrong."""
    if not isinstance(obj, dict):
        raise InputError(f"expected an object of seed -> [[start, stop], ...], got {obj!r}")
    out: SceneRecord = {}
    for seed, ranges in obj.items():
        if not (isinstance(seed, str) and seed.isdigit()):
            raise InputError(f"seed {seed!r} is not a whole number")
        if not isinstance(ranges, list):
            raise InputError(f"seed {seed}: expected a list of [start, stop], got {ranges!r}")
        for r in ranges:
            if not (
                isinstance(r, list)
                and len(r) == 2
                and all(isinstance(x, int) and not isinstance(x, bool) for x in r)
                and 0 <= r[0] < r[1]
            ):
                raise InputError(f"seed {seed}: {r!r} is not a range [start, stop) of frames")
        out[seed] = [list(r) for r in ranges]
    return out


def describe(record: Mapping[str, list[list[int]]]) -> str:
    """``seed 0 frames 0-3199; seed 2 frames 0-99, 200-299`` (inclusive, for people)."""
    parts = []
    for seed, ranges in record.items():
        spans = ", ".join(f"{a}-{b - 1}" if b - a > 1 else f"{a}" for a, b in ranges)
        parts.append(f"seed {seed} frames {spans}")
    return "; ".join(parts) or "no vlink synth frames"


def dataset_seed(split: DatasetSplit) -> int | None:
    """The seed of the ``vlink synth`` run that made ``split`` (None where none is recorded).

    Read from the ``dataset.yaml`` beside the split, else from the run's ``config.yaml``
    (written when the run starts, so an unfinished or sharded run has it too). A symlinked
    split is read where it lives, so a root assembled of links to the splits of several runs
    (one run's ``train``, another's ``val``) keeps each split's own seed.
    """
    for name in ("dataset.yaml", "config.yaml"):
        meta = split.root.resolve().parent / name
        if not meta.is_file():
            continue
        try:
            seed = yaml.safe_load(meta.read_text(encoding="utf-8")).get("seed")
        except (OSError, UnicodeDecodeError, yaml.YAMLError, AttributeError) as e:
            raise DataError(f"cannot read the dataset seed from {str(meta)!r}: {e}") from None
        if isinstance(seed, int):
            return seed
    return None


def trained_scenes(splits: Sequence[DatasetSplit], limit: int | None = None) -> SceneRecord:
    """The ``vlink synth`` scenes of the first ``limit`` images of the joined ``splits``
    (all where None), as :class:`BallDataset` takes them: the record a checkpoint keeps
    (:mod:`vlink.data.scenes`). Images without a frame index (not made by ``vlink synth``)
    name no scene and are left out."""
    pairs, left = [], limit
    for split in splits:
        images = split.images if left is None else split.images[: max(left, 0)]
        if left is not None:
            left -= len(images)
        if not images or not any("frame_index" in im for im in images):
            continue
        seed = dataset_seed(split)
        if seed is not None:
            pairs += [(seed, int(im["frame_index"])) for im in images if "frame_index" in im]
    return record_of(pairs)


def scenes_seen(
    split: DatasetSplit, record: SceneRecord | None, limit: int | None = None
) -> int | None:
    """How many of the first ``limit`` images of ``split`` (all where None) are scenes of
    ``record`` (a model's ``train_scenes``): None where that cannot be told (no record, a
    split that is not ``vlink synth``'s, or one whose dataset.yaml cannot be read)."""
    images = split.images if limit is None else split.images[:limit]
    if record is None or not any("frame_index" in im for im in images):
        return None
    try:
        seed = dataset_seed(split)
    except DataError:  # a warning is not worth stopping a job for
        return None
    if seed is None:
        return None
    return count_in(record, seed, (int(im["frame_index"]) for im in images if "frame_index" in im))


def warn_if_trained_on(
    job: str, split: DatasetSplit, scenes: SceneRecord | None, limit: int | None = None
) -> int | None:
    """How many of the first ``limit`` images of ``split`` (the ones the job scores) the model
    (its ``train_scenes``) was trained on, with a line on stderr where any are: their figures
    flatter the model. None: cannot be told."""
    seen = scenes_seen(split, scenes, limit)
    if seen:
        n = len(split) if limit is None else min(limit, len(split))
        print(
            f"{job}: {seen} of the {n} images scored in {str(split.root)!r} are scenes the "
            f"model was trained on ({describe(scenes)}), so its figures there flatter it: "
            "score it on frames it has not seen (a dataset of another --seed)",
            file=sys.stderr,
        )
    return seen
