"""``vlink show``: a contact sheet of a dataset split, to check the data by eye.

    vlink show data/balls --out sheet.png                # 16 frames of val
    vlink show data/balls --out sheet.png --n 8 --split train

Each tile pairs the colour image (boxes, class names and visible fractions drawn; crowd
balls, those with too few visible pixels to count, in grey) with the depth, colour-mapped
from 0.5 m (blue) to 4.5 m (red), invalid black; a colour bar under the tiles gives the
scale in metres.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from vlink.data.dataset import DatasetSplit
from vlink.errors import ConfigError, DataError, InputError
from vlink.io import check_not_over_inputs, check_output_file, write_bytes
from vlink.jobs import JobParser, print_summary

#: Box colours per class index (RGB), cycling.
_PALETTE = [(40, 120, 255), (255, 60, 60), (255, 220, 0), (240, 240, 240), (0, 220, 120)]


def depth_colormap(depth_m: np.ndarray, z_min: float = 0.5, z_max: float = 4.5) -> np.ndarray:
    """(H, W) depth [m] -> (H, W, 3) uint8 RGB (turbo colour map), invalid pixels black."""
    d = np.nan_to_num(np.asarray(depth_m, np.float64), nan=0.0)
    t = np.clip((d - z_min) / (z_max - z_min), 0, 1)
    bgr = cv2.applyColorMap(np.rint(t * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    rgb = bgr[..., ::-1].copy()
    rgb[~(d > 0)] = 0
    return rgb


#: the colour bar's height [px]: the gradient, then its tick labels
BAR_H, _GRADIENT_H = 34, 14


def depth_colorbar(width: int, z_min: float = 0.5, z_max: float = 4.5) -> np.ndarray:
    """(BAR_H, width, 3) uint8 RGB: the scale of :func:`depth_colormap`. Column ``u`` of the
    gradient (its first ``_GRADIENT_H`` rows) is the colour of depth ``z_min + (z_max -
    z_min) u / (width - 1)``; under it, ticks every metre from ``z_min`` and what black is."""
    if width < 2:
        raise InputError(f"a colour bar needs at least 2 columns, got {width}")
    bar = np.full((BAR_H, width, 3), 255, np.uint8)
    z = np.linspace(z_min, z_max, width)
    bar[:_GRADIENT_H] = depth_colormap(z[None, :], z_min, z_max)
    font, black = cv2.FONT_HERSHEY_SIMPLEX, (0, 0, 0)
    for tick in np.arange(z_min, z_max + 1e-9, 1.0):
        u = round((tick - z_min) / (z_max - z_min) * (width - 1))
        cv2.line(bar, (u, _GRADIENT_H), (u, _GRADIENT_H + 3), black, 1)
        text = f"{tick:g} m"
        (tw, _), _ = cv2.getTextSize(text, font, 0.4, 1)
        x = min(max(u - tw // 2, 0), width - tw)
        cv2.putText(bar, text, (x, BAR_H - 4), font, 0.4, black, 1, cv2.LINE_AA)
    note = "depth; black: no return"
    (tw, _), _ = cv2.getTextSize(note, font, 0.4, 1)
    if width > 4 * tw:  # room between the ticks' labels
        cv2.putText(bar, note, ((width - tw) // 2 + width // 8, BAR_H - 4), font, 0.4, black, 1,
                    cv2.LINE_AA)  # fmt: skip
    return bar


def draw_tile(split: DatasetSplit, i: int) -> np.ndarray:
    """Colour with labels | colour-mapped depth, side by side (H, 2W, 3) uint8 RGB."""
    f = split[i]
    rgb = np.ascontiguousarray(f.rgb.copy())
    for lab in f.labels:
        x1, y1, x2, y2 = (round(float(v)) for v in lab.box_xyxy)
        col = (150, 150, 150) if lab.iscrowd else _PALETTE[lab.class_id % len(_PALETTE)]
        cv2.rectangle(rgb, (x1, y1), (x2 - 1, y2 - 1), col, 1, cv2.LINE_AA)
        text = f"{lab.class_name} {lab.visible_fraction:.2f}"
        y_text = y1 - 3 if y1 > 12 else y2 + 11
        cv2.putText(rgb, text, (x1, y_text), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 2)
        cv2.putText(rgb, text, (x1, y_text), cv2.FONT_HERSHEY_SIMPLEX, 0.35, col, 1)
    cv2.putText(rgb, f"#{f.image_id}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1)
    return np.concatenate([rgb, depth_colormap(f.depth_m)], axis=1)


def split_names(root: Path, with_images: bool = False) -> list[str]:
    """The split folders (holding annotations.json) under ``root``; only those with frames
    where ``with_images``."""
    if not root.is_dir():
        return []
    found = [p for p in sorted(root.iterdir()) if (p / "annotations.json").is_file()]
    return [p.name for p in found if not with_images or len(DatasetSplit(p))]


def find_split(dataset: str | Path, split: str | None) -> DatasetSplit:
    """``dataset/split`` (``split`` None: ``val``), or ``dataset`` itself where it is a split
    folder (then ``split`` must be None); DataError naming what is missing."""
    root = Path(dataset)
    if (root / "annotations.json").is_file():
        if split not in (None, root.name):
            raise ConfigError(
                f"{str(root)!r} is a split folder: --split picks a split of a dataset folder"
            )
        return DatasetSplit(root)
    name = split or "val"
    if not root.exists():
        raise DataError(f"dataset {str(root)!r} does not exist")
    if not (root / name).is_dir():
        have = split_names(root)
        raise DataError(
            f"no split {name!r} in {str(root)!r}"
            + (f" (it has {', '.join(have)})" if have else ": not a dataset made by vlink synth")
        )
    return DatasetSplit(root / name)


def run(
    dataset: str | Path, out: str | Path, n: int = 16, split: str | None = None
) -> tuple[Path, DatasetSplit, int]:
    """Write the contact sheet of the first ``n`` frames of ``dataset/split`` to ``out`` (PNG);
    return the file, the split and how many frames it shows."""
    if n < 1:
        raise ConfigError(f"--n must be at least 1, got {n}")
    check_output_file(out)
    if Path(out).suffix.lower() != ".png":
        raise ConfigError(f"--out {str(out)!r}: the contact sheet is a PNG, name it *.png")
    sp = find_split(dataset, split)
    check_not_over_inputs(out, [("dataset split", sp.root)])
    if not len(sp):
        others = [n for n in split_names(sp.root.parent, with_images=True) if n != sp.root.name]
        raise DataError(
            f"{str(sp.root)!r} has no images"
            + (f": show another split (--split {' or '.join(others)})" if others else "")
        )
    tiles = [draw_tile(sp, i) for i in range(min(n, len(sp)))]
    cols = 2 if len(tiles) > 1 else 1
    rows = -(-len(tiles) // cols)
    h, w, _ = tiles[0].shape
    sheet = np.zeros((rows * h, cols * w, 3), np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, cols)
        sheet[r * h : r * h + t.shape[0], c * w : c * w + t.shape[1]] = t
    sheet = np.concatenate([sheet, depth_colorbar(sheet.shape[1])], axis=0)
    ok, buf = cv2.imencode(".png", sheet[..., ::-1])
    if not ok:
        raise DataError("PNG encoding of the contact sheet failed")
    write_bytes(out, buf.tobytes())
    return Path(out), sp, len(tiles)


def main(argv: list[str] | None = None) -> int:
    doc = (__doc__ or "").strip()
    p = JobParser(
        prog="vlink show",
        description=doc.split("\n\n")[0],
        epilog=doc.partition("\n\n")[2],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("dataset", help="dataset folder (made by vlink synth) or one split folder")
    p.add_argument("--out", required=True, help="contact sheet PNG to write")
    p.add_argument("--n", type=int, default=16, help="frames to show (default 16)")
    p.add_argument("--split", help="split of a dataset folder to show (default val)")
    args = p.parse_args(argv)
    path, sp, shown = run(args.dataset, args.out, args.n, args.split)
    print_summary("vlink show", {"contact sheet": path}, {"frames": shown, "split": str(sp.root)})
    return 0
