"""Reading a synthesised dataset split (docs/design.md, "Dataset on disk").

A split folder holds ``annotations.json`` (COCO detection, with vlink's extra fields),
``rgb/NNNNNN.png`` (8-bit RGB) and ``depth/NNNNNN.png`` (uint16 millimetres, 0 = invalid).
This module is the one reader that training, evaluation and localisation share.

>>> split = DatasetSplit("out/test")                      # doctest: +SKIP
>>> frame = split[0]; frame.rgb.shape, frame.depth_m.dtype  # doctest: +SKIP
((424, 512, 3), dtype('float32'))
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vlink.errors import DataError, InputError
from vlink.geometry import check_K, check_rigid


@dataclass(frozen=True)
class BallLabel:
    """One labelled ball of a frame. Box in edge-coordinate ``xyxy`` pixels."""

    id: int
    class_id: int  # 0-based index into DatasetSplit.class_names
    class_name: str
    box_xyxy: np.ndarray  # (4,) float64
    iscrowd: bool
    area: float
    center_cam: np.ndarray  # (3,) [m]
    center_world: np.ndarray  # (3,) [m]
    radius: float  # [m]
    visible_fraction: float
    segmentation: dict[str, Any] = field(repr=False, default_factory=dict)  # COCO RLE

    def mask(self, height: int, width: int) -> np.ndarray:
        """(H, W) bool mask decoded from the RLE."""
        from pycocotools import mask as mask_utils

        rle = dict(self.segmentation)
        if isinstance(rle.get("counts"), str):
            rle["counts"] = rle["counts"].encode("ascii")
        if not rle:
            raise DataError(f"annotation {self.id} has no segmentation")
        m = mask_utils.decode(rle)
        if m.shape != (height, width):
            raise DataError(f"annotation {self.id}: mask shape {m.shape} != {(height, width)}")
        return m.astype(bool)


@dataclass(frozen=True)
class Frame:
    """One RGB-D frame with its camera and labels."""

    image_id: int
    rgb: np.ndarray  # (H, W, 3) uint8 RGB
    depth_m: np.ndarray  # (H, W) float32 metres, 0 = invalid
    K: np.ndarray  # (3, 3) float64, pixel-index coordinates
    T_world_cam: np.ndarray  # (4, 4) float64
    labels: list[BallLabel]


def _not_a_split(root: Path) -> str:
    """Why ``root`` is no split, with the likely mix-up: a path inside a split (a split
    given for its dataset, to a job that adds ``train/`` to its ``--data``; a split's
    annotations.json), a path that does not exist, or a dataset given for a split."""
    head = f"{str(root)!r} is not a dataset split"
    if (root.parent / "annotations.json").is_file():
        return (
            f"{head}, but {str(root.parent)!r} is: give that where a split is asked for "
            f"(val --data), its dataset folder {str(root.parent.parent)!r} where a dataset "
            "is (train --data)"
        )
    if not root.exists():
        return f"{head}: it does not exist"
    if root.is_dir():
        splits = [p for p in sorted(root.iterdir()) if (p / "annotations.json").is_file()]
        if splits:
            return f"{head} but a dataset: give one of its splits, {', '.join(map(str, splits))}"
    return f"{head}: no annotations.json"


class DatasetSplit:
    """A COCO split on disk: ``len(split)``, ``split[i]`` -> :class:`Frame`, iteration."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)
        ann = self.root / "annotations.json"
        if not ann.is_file():
            raise DataError(_not_a_split(self.root))
        try:
            self.coco: dict[str, Any] = json.loads(ann.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise DataError(f"{str(ann)!r} is not valid JSON: {e}") from None
        check_split_schema(self.coco, ann)
        cats = sorted(self.coco["categories"], key=lambda c: c["id"])
        self.category_ids: list[int] = [c["id"] for c in cats]
        self.class_names: list[str] = [c["name"] for c in cats]
        self._cat_index = {cid: i for i, cid in enumerate(self.category_ids)}
        self.images: list[dict[str, Any]] = sorted(self.coco["images"], key=lambda im: im["id"])
        self._anns: dict[int, list[dict[str, Any]]] = {im["id"]: [] for im in self.images}
        for a in self.coco["annotations"]:
            self._anns.setdefault(a["image_id"], []).append(a)

    @property
    def annotation_file(self) -> Path:
        return self.root / "annotations.json"

    def __len__(self) -> int:
        return len(self.images)

    def require_images(self, what: str = "dataset split") -> DatasetSplit:
        """This split, or DataError naming it if it holds no frame (a dataset of a few frames
        can leave a split empty: ``splits`` gives each split a share of ``frames``)."""
        if not self.images:
            raise DataError(
                f"{what} {str(self.root)!r} has no images (a split of a --frames N dataset "
                "holds its share of N: make more frames)"
            )
        return self

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self[i]

    def __getitem__(self, i: int) -> Frame:
        im = self.images[i]
        return Frame(
            image_id=im["id"],
            rgb=self.read_rgb(i),
            depth_m=self.read_depth(i),
            K=np.asarray(im["K"], dtype=np.float64),
            T_world_cam=np.asarray(im["T_world_cam"], dtype=np.float64),
            labels=self.labels(i),
        )

    def labels(self, i: int) -> list[BallLabel]:
        """The labels of image ``i`` (by position), without reading its pixels."""
        out = []
        for a in self._anns.get(self.images[i]["id"], []):
            x, y, w, h = a["bbox"]
            cls = self._cat_index[a["category_id"]]
            out.append(
                BallLabel(
                    id=a["id"],
                    class_id=cls,
                    class_name=self.class_names[cls],
                    box_xyxy=np.array([x, y, x + w, y + h], dtype=np.float64),
                    iscrowd=bool(a.get("iscrowd", 0)),
                    area=float(a.get("area", w * h)),
                    center_cam=np.asarray(a["center_cam"], dtype=np.float64),
                    center_world=np.asarray(a["center_world"], dtype=np.float64),
                    radius=float(a["radius"]),
                    visible_fraction=float(a.get("visible_fraction", 1.0)),
                    segmentation=a.get("segmentation") or {},
                )
            )
        return out

    def read_rgb(self, i: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB of image ``i``; DataError if its size is not the annotation's
        (its boxes would be misplaced)."""
        path = self.root / self.images[i]["file_name"]
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise DataError(f"cannot read colour image {str(path)!r}")
        self._check_size(i, bgr, path)
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def read_depth(self, i: int) -> np.ndarray:
        """(H, W) float32 depth [m] of image ``i``; 0 = invalid."""
        im = self.images[i]
        path = self.root / im["depth_file"]
        raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if raw is None or raw.dtype != np.uint16 or raw.ndim != 2:
            raise DataError(f"cannot read 16-bit depth image {str(path)!r}")
        self._check_size(i, raw, path)
        return raw.astype(np.float32) * np.float32(im.get("depth_scale", 0.001))

    def _check_size(self, i: int, pixels: np.ndarray, path: Path) -> None:
        im = self.images[i]
        if pixels.shape[:2] != (im["height"], im["width"]):
            raise DataError(
                f"{str(path)!r} is {pixels.shape[1]}x{pixels.shape[0]} px, but the split's "
                f"annotations.json says image {im['id']} is {im['width']}x{im['height']}"
            )


#: keys a vlink synth split holds: of each image, each annotation and each category
IMAGE_KEYS = ("id", "file_name", "depth_file", "width", "height", "K", "T_world_cam")
ANNOTATION_KEYS = ("id", "image_id", "category_id", "bbox", "center_cam", "center_world", "radius")
CATEGORY_KEYS = ("id", "name")


def check_split_schema(coco: object, ann: Path) -> None:
    """DataError naming the first thing in ``coco`` (a parsed annotations.json) that a split
    written by ``vlink synth`` would hold and this one does not: the COCO lists, the keys
    above, and their values (:func:`_check_values`)."""
    if not isinstance(coco, dict):
        raise DataError(f"{str(ann)!r} holds {type(coco).__name__}, not a COCO object")
    for key in ("images", "annotations", "categories"):
        if key not in coco:
            raise DataError(f"{str(ann)!r} lacks the COCO key {key!r}")
        if not isinstance(coco[key], list):
            raise DataError(f"{str(ann)!r}: {key!r} is not a list")
    not_vlink = f"{str(ann)!r} is not a vlink synth split:"
    for key, keys in (
        ("images", IMAGE_KEYS),
        ("annotations", ANNOTATION_KEYS),
        ("categories", CATEGORY_KEYS),
    ):
        for n, item in enumerate(coco[key]):
            missing = [k for k in keys if not isinstance(item, dict) or k not in item]
            if missing:
                raise DataError(f"{not_vlink} {key}[{n}] lacks {', '.join(map(repr, missing))}")
    _check_values(coco, ann, not_vlink)


def _whole(v: object) -> bool:
    """A whole number: an int, or a float of one (``96.0``, as other JSON writers give)."""
    if isinstance(v, float):
        return v.is_integer()
    return isinstance(v, int) and not isinstance(v, bool)


def _finite(v: object, shape: tuple[int, ...]) -> bool:
    """Whether ``v`` is a finite real number (``shape`` ()) or nested lists of them."""
    if not shape:
        return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    return isinstance(v, list) and len(v) == shape[0] and all(_finite(x, shape[1:]) for x in v)


def _check_values(coco: dict, ann: Path, not_vlink: str) -> None:
    """The values behind the keys: types, shapes, finite numbers, ids that exist once, and
    boxes of positive size inside their image: a wrong one raises DataError here, before
    any job reads it."""

    def bad(where: str, what: str, value: object) -> DataError:
        return DataError(f"{not_vlink} {where} {what}, got {value!r}"[:300])

    cat_ids: set[int] = set()
    for n, c in enumerate(coco["categories"]):
        if not _whole(c["id"]) or c["id"] in cat_ids:
            raise bad(f"categories[{n}]'s id", "is not a whole number of its own", c["id"])
        if not isinstance(c["name"], str):
            raise bad(f"categories[{n}]'s name", "is not a string", c["name"])
        cat_ids.add(c["id"])
    sizes: dict[int, tuple[int, int]] = {}
    for n, im in enumerate(coco["images"]):
        where = f"images[{n}]'s"
        if not _whole(im["id"]) or im["id"] in sizes:
            raise bad(f"{where} id", "is not a whole number of its own", im["id"])
        for key in ("file_name", "depth_file"):
            if not isinstance(im[key], str) or not im[key]:
                raise bad(f"{where} {key}", "is not a file name", im[key])
        for key in ("width", "height"):
            if not _whole(im[key]) or im[key] < 1:
                raise bad(f"{where} {key}", "is not a positive whole number of pixels", im[key])
        if not _finite(im["K"], (3, 3)):
            raise bad(f"{where} K", "is not 3x3 finite numbers", im["K"])
        if not _finite(im["T_world_cam"], (4, 4)):
            raise bad(f"{where} T_world_cam", "is not 4x4 finite numbers", im["T_world_cam"])
        try:  # what the localiser will ask of them, named here with the image
            check_K(im["K"])
            check_rigid(im["T_world_cam"], "T_world_cam")
        except InputError as e:
            raise DataError(f"{not_vlink} {where} {e}") from None
        if "frame_index" in im and (not _whole(im["frame_index"]) or im["frame_index"] < 0):
            raise bad(f"{where} frame_index", "is not a whole number >= 0", im["frame_index"])
        scale = im.get("depth_scale", 0.001)
        if not (_finite(scale, ()) and scale > 0):
            raise bad(f"{where} depth_scale", "is not a positive number", scale)
        sizes[im["id"]] = (im["width"], im["height"])
    ann_ids: set[int] = set()
    for n, a in enumerate(coco["annotations"]):
        where = f"annotations[{n}]'s"
        if not _whole(a["id"]) or a["id"] in ann_ids:
            raise bad(f"{where} id", "is not a whole number of its own", a["id"])
        ann_ids.add(a["id"])
        if not _whole(a["image_id"]) or a["image_id"] not in sizes:
            raise bad(f"{where} image_id", "names no image of the split", a["image_id"])
        if not _whole(a["category_id"]):
            raise bad(f"{where} category_id", "is not a whole number", a["category_id"])
        if a["category_id"] not in cat_ids:
            raise DataError(
                f"{str(ann)!r}: annotations[{n}] has category_id {a['category_id']!r}, "
                f"which no category defines ({sorted(cat_ids)})"
            )
        box = a["bbox"]
        if not _finite(box, (4,)):
            raise bad(f"{where} bbox", "is not [x, y, w, h] of finite numbers", box)
        x, y, w, h = box
        width, height = sizes[a["image_id"]]
        tol = 0.5  # px, on every side
        if w <= 0 or h <= 0 or min(x, y) < -tol or x + w > width + tol or y + h > height + tol:
            raise bad(
                f"{where} bbox",
                f"is not a box of positive size inside its {width}x{height} image",
                box,
            )
        for key in ("center_cam", "center_world"):
            if not _finite(a[key], (3,)):
                raise bad(f"{where} {key}", "is not 3 finite numbers [m]", a[key])
        if not (_finite(a["radius"], ()) and a["radius"] > 0):
            raise bad(f"{where} radius", "is not a positive number [m]", a["radius"])
        if a.get("iscrowd", 0) not in (0, 1):  # True and False are 1 and 0
            raise bad(f"{where} iscrowd", "is not 0 or 1", a["iscrowd"])
        for key in ("area", "visible_fraction"):
            if key in a and not (_finite(a[key], ()) and a[key] >= 0):
                raise bad(f"{where} {key}", "is not a number >= 0", a[key])
        if not isinstance(a.get("segmentation") or {}, dict | list):
            raise bad(f"{where} segmentation", "is not a COCO segmentation", a["segmentation"])


def write_depth_png(
    path: str | os.PathLike[str], depth_m: np.ndarray, scale: float = 0.001, durable: bool = True
) -> None:
    """Atomically write float metres as a uint16 PNG in units of ``scale`` (0 = invalid).

    ``durable=False`` skips the fsync (:func:`vlink.io.atomic_write`)."""
    from vlink.io import write_bytes

    d = np.asarray(depth_m)
    d = d.astype(np.float32 if d.dtype == np.float32 else np.float64, copy=False)
    units = np.rint(d / d.dtype.type(scale))  # NaN stays NaN and fails the range test
    units[~((units >= 0) & (units <= 65535))] = 0
    ok, buf = cv2.imencode(".png", units.astype(np.uint16))
    if not ok:
        raise DataError(f"PNG encoding failed for {str(path)!r}")
    write_bytes(path, buf.tobytes(), durable=durable)


def write_rgb_png(path: str | os.PathLike[str], rgb: np.ndarray, durable: bool = True) -> None:
    """Atomically write an (H, W, 3) uint8 RGB image as PNG (``durable``: as for depth)."""
    from vlink.io import write_bytes

    bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    # Huffman-only deflate: 12 % faster than OpenCV's default on these frames, same size
    ok, buf = cv2.imencode(
        ".png", bgr, [cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY]
    )
    if not ok:
        raise DataError(f"PNG encoding failed for {str(path)!r}")
    write_bytes(path, buf.tobytes(), durable=durable)
