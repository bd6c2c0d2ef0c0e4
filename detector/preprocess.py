"""THE preprocessing of vlink's detector: training, evaluation, export checks and the
runtime all call :func:`preprocess`, and the ONNX metadata records :data:`PREPROCESS_SPEC`.

Letterbox: the image is resized by one factor ``r = min(W_in / W, H_in / H)`` to
``(round(W r), round(H r))`` with bilinear interpolation (cv2.INTER_LINEAR), pasted at
integer offsets ``(pad_x, pad_y)`` that centre it on a ``(H_in, W_in)`` canvas of grey
``PAD_VALUE``, kept in RGB order and scaled to float32 in [0, 1], laid out NCHW.

Boxes map between the two as edge coordinates (a pixel's left edge x in the image lands at
``x * sx + pad_x`` on the canvas, with ``sx = round(W r) / W``): :meth:`LetterboxInfo.to_input`
and :meth:`LetterboxInfo.to_image` are exact inverses.

Accepted images: (H, W, 3) uint8 RGB; (H, W) or (H, W, 1) uint8 grey is replicated to three
channels (documented fallback for mono cameras). Anything else is an InputError (a ValueError).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vlink.errors import InputError

PAD_VALUE = 114
PREPROCESS_SPEC = {
    "resize": "letterbox",
    "interpolation": "bilinear (cv2.INTER_LINEAR)",
    "pad_value": PAD_VALUE,
    "pad": "centred, integer offsets",
    "color_order": "RGB",
    "scale": "x / 255",
    "dtype": "float32",
    "layout": "NCHW",
}


@dataclass(frozen=True)
class LetterboxInfo:
    """How an (height, width) image sits on the network input canvas."""

    width: int
    height: int
    sx: float
    sy: float
    pad_x: int
    pad_y: int

    def to_input(self, boxes_xyxy: np.ndarray) -> np.ndarray:
        """(M, 4) image-pixel boxes -> network-input-pixel boxes."""
        b = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
        s = np.array([self.sx, self.sy, self.sx, self.sy])
        return b * s + np.array([self.pad_x, self.pad_y, self.pad_x, self.pad_y])

    def to_image(self, boxes_xyxy: np.ndarray) -> np.ndarray:
        """(M, 4) network-input-pixel boxes -> image-pixel boxes, clipped to the image."""
        b = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
        b = (b - np.array([self.pad_x, self.pad_y, self.pad_x, self.pad_y])) / np.array(
            [self.sx, self.sy, self.sx, self.sy]
        )
        b[:, 0::2] = np.clip(b[:, 0::2], 0.0, self.width)
        b[:, 1::2] = np.clip(b[:, 1::2], 0.0, self.height)
        return b


def check_image(rgb: np.ndarray) -> np.ndarray:
    """Validate an image; return it as (H, W, 3) uint8 (grey replicated). InputError otherwise."""
    if not isinstance(rgb, np.ndarray):
        raise InputError(f"image must be a numpy array, got {type(rgb).__name__}")
    if rgb.dtype != np.uint8:
        raise InputError(f"image must be uint8 RGB, got dtype {rgb.dtype}")
    if rgb.ndim == 3 and rgb.shape[2] == 1:
        rgb = rgb[:, :, 0]
    if rgb.ndim == 2:
        rgb = np.repeat(rgb[:, :, None], 3, axis=2)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise InputError(f"image must have shape (H, W, 3) RGB or (H, W) grey, got {rgb.shape}")
    if rgb.shape[0] == 0 or rgb.shape[1] == 0:
        raise InputError(f"image has size 0: shape {rgb.shape}")
    return rgb


def letterbox_info(height: int, width: int, input_size: tuple[int, int]) -> LetterboxInfo:
    """The letterbox of an (height, width) image on an ``input_size = (W_in, H_in)`` canvas."""
    w_in, h_in = int(input_size[0]), int(input_size[1])
    r = min(w_in / width, h_in / height)
    new_w = min(w_in, max(1, round(width * r)))
    new_h = min(h_in, max(1, round(height * r)))
    return LetterboxInfo(
        width=width,
        height=height,
        sx=new_w / width,
        sy=new_h / height,
        pad_x=(w_in - new_w) // 2,
        pad_y=(h_in - new_h) // 2,
    )


def letterbox(rgb: np.ndarray, input_size: tuple[int, int]) -> tuple[np.ndarray, LetterboxInfo]:
    """(H, W, 3) uint8 -> (H_in, W_in, 3) uint8 canvas and its :class:`LetterboxInfo`."""
    rgb = check_image(rgb)
    h, w = rgb.shape[:2]
    info = letterbox_info(h, w, input_size)
    new_w, new_h = round(w * info.sx), round(h * info.sy)
    w_in, h_in = int(input_size[0]), int(input_size[1])
    canvas = np.full((h_in, w_in, 3), PAD_VALUE, dtype=np.uint8)
    if (new_w, new_h) == (w, h):
        resized = rgb
    else:
        resized = cv2.resize(rgb, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    canvas[info.pad_y : info.pad_y + new_h, info.pad_x : info.pad_x + new_w] = resized
    return canvas, info


def to_tensor_layout(canvas: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 -> (3, H, W) float32 in [0, 1]."""
    return np.ascontiguousarray(canvas.transpose(2, 0, 1), dtype=np.float32) * np.float32(
        1.0 / 255.0
    )


def preprocess(rgb: np.ndarray, input_size: tuple[int, int]) -> tuple[np.ndarray, LetterboxInfo]:
    """Image -> network input (1, 3, H_in, W_in) float32 and its :class:`LetterboxInfo`.

    >>> x, info = preprocess(np.zeros((424, 512, 3), np.uint8), (320, 256))
    >>> x.shape, info.pad_y
    ((1, 3, 256, 320), 0)
    """
    canvas, info = letterbox(rgb, input_size)
    return to_tensor_layout(canvas)[None], info
