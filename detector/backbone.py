"""Darknet backbones of YOLOv2: Darknet-19 (with the passthrough/reorg layer) and tiny.

Both are the networks of Darknet's ``yolov2.cfg`` / ``yolov2-tiny.cfg``: 3x3 and 1x1
convolutions, each followed by batch norm and leaky ReLU (slope 0.1), with 2x2 max pools
between stages, for a total stride of 32. A ``width`` multiplier scales every channel
count (rounded to a multiple of 8, at least 8), so a small model fits a CPU budget.

The tiny backbone may also end at stride 16 or 8: its last one or two stride-2 pools become
the stride-1 pool that ``yolov2-tiny.cfg`` already uses for its sixth, so the layer list
and receptive field stay Darknet's while the grid gets finer (a 20 px ball in a 32 px cell
is where stride 32 loses recall and box precision). Its seven 3x3 convolutions may be given
explicit channel counts, to pay for the finer grid.

Shapes: input (N, 3, H, W) float in [0, 1], H and W multiples of 32; output
(N, out_channels, H/s, W/s) for the output stride s.
"""

from __future__ import annotations

import torch
from torch import nn

from vlink.errors import InputError


def scaled(channels: int, width: float) -> int:
    """``channels * width`` rounded to a multiple of 8 (at least 8)."""
    return max(8, round(channels * width / 8.0) * 8)


class ConvBNLeaky(nn.Sequential):
    """Darknet's ``[convolutional] batch_normalize=1 activation=leaky``.

    Conv (no bias), batch norm, LeakyReLU(0.1).
    """

    def __init__(self, c_in: int, c_out: int, k: int) -> None:
        super().__init__(
            nn.Conv2d(c_in, c_out, k, stride=1, padding=k // 2, bias=False),
            nn.BatchNorm2d(c_out),
            nn.LeakyReLU(0.1, inplace=True),
        )


class Reorg(nn.Module):
    """Darknet's ``[reorg] stride=2`` (space-to-depth): (N, C, H, W) -> (N, 4C, H/2, W/2)."""

    def __init__(self, stride: int = 2) -> None:
        super().__init__()
        self.stride = stride

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return nn.functional.pixel_unshuffle(x, self.stride)


#: channels of the seven 3x3 convolutions of ``yolov2-tiny.cfg`` at width 1.
TINY_CHANNELS = (16, 32, 64, 128, 256, 512, 1024)


class TinyDarknet(nn.Module):
    """The backbone of ``yolov2-tiny.cfg``: six conv+pool stages, then a 3x3 conv.

    The sixth pool has stride 1 (its 2x2 window reaches one cell past the right and bottom
    edges, so the grid keeps its size); with ``stride`` 16 or 8 the fifth (and fourth) do
    too. ``channels``: the seven conv widths (default :data:`TINY_CHANNELS` times ``width``).

    One difference from Darknet: the cell past the edge is a zero here (``ZeroPad2d``),
    where Darknet's ``forward_maxpool_layer`` leaves it out of the max (``-FLT_MAX``). So
    the last column and row of a stride-1 pool give ``max(x, 0)`` where Darknet gives
    ``max(x)``, which differs where the leaky ReLU's outputs there are all negative; every
    other cell is Darknet's. The shipped model was trained so; edge padding (which equals
    Darknet's for a max) would change its network, so it waits for a retrain.
    """

    def __init__(
        self, width: float = 1.0, stride: int = 32, channels: tuple[int, ...] | None = None
    ) -> None:
        super().__init__()
        n_down = {8: 3, 16: 4, 32: 5}.get(stride)
        if n_down is None:
            raise InputError(f"tiny backbone stride must be 8, 16 or 32, got {stride}")
        if channels is None:
            c = [scaled(n, width) for n in TINY_CHANNELS]
        elif len(channels) != len(TINY_CHANNELS) or min(channels) < 1:
            raise InputError(f"channels must be 7 positive counts, got {list(channels)}")
        else:
            c = [int(n) for n in channels]
        layers: list[nn.Module] = []
        c_in = 3
        for i in range(6):
            layers.append(ConvBNLeaky(c_in, c[i], 3))
            if i < n_down:
                layers.append(nn.MaxPool2d(2, 2))
            else:
                layers += [nn.ZeroPad2d((0, 1, 0, 1)), nn.MaxPool2d(2, 1)]
            c_in = c[i]
        layers.append(ConvBNLeaky(c[5], c[6], 3))
        self.features = nn.Sequential(*layers)
        self.out_channels = c[6]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.features(x)


def _darknet19_stage(c_in: int, spec: list[tuple[int, int]]) -> tuple[nn.Sequential, int]:
    layers = []
    for c_out, k in spec:
        layers.append(ConvBNLeaky(c_in, c_out, k))
        c_in = c_out
    return nn.Sequential(*layers), c_in


class Darknet19(nn.Module):
    """Darknet-19 with YOLOv2's detection convolutions and passthrough (``yolov2.cfg``).

    The 26x26-grid features (stride 16, 512 channels at width 1) pass through a 1x1 conv
    to 64 channels, are reorganised (space-to-depth, x4 channels, stride 32) and
    concatenated with the 1024-channel stride-32 features before a final 3x3 conv.
    """

    def __init__(self, width: float = 1.0) -> None:
        super().__init__()

        def s(n: int) -> int:
            return scaled(n, width)

        pool = nn.MaxPool2d(2, 2)
        self.stem, c = _darknet19_stage(3, [(s(32), 3)])
        stages: list[nn.Module] = []
        specs = [
            [(s(64), 3)],
            [(s(128), 3), (s(64), 1), (s(128), 3)],
            [(s(256), 3), (s(128), 1), (s(256), 3)],
            [(s(512), 3), (s(256), 1), (s(512), 3), (s(256), 1), (s(512), 3)],
        ]
        for spec in specs:
            block, c = _darknet19_stage(c, spec)
            stages += [pool, block]
        self.to_stride16 = nn.Sequential(*stages)
        c16 = c
        block, c = _darknet19_stage(
            c, [(s(1024), 3), (s(512), 1), (s(1024), 3), (s(512), 1), (s(1024), 3)]
        )
        # detection convolutions of yolov2.cfg
        det, c = _darknet19_stage(c, [(s(1024), 3), (s(1024), 3)])
        self.to_stride32 = nn.Sequential(pool, block, det)
        self.passthrough = nn.Sequential(ConvBNLeaky(c16, s(64), 1), Reorg(2))
        self.fuse = ConvBNLeaky(c + 4 * s(64), s(1024), 3)
        self.out_channels = s(1024)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f16 = self.to_stride16(self.stem(x))  # (N, C16, H/16, W/16)
        f32 = self.to_stride32(f16)  # (N, C32, H/32, W/32)
        route = self.passthrough(f16)  # (N, 4*64w, H/32, W/32)
        return self.fuse(torch.cat([route, f32], dim=1))


def build_backbone(
    arch: str, width: float, stride: int = 32, channels: tuple[int, ...] | None = None
) -> nn.Module:
    """``"tiny"`` -> :class:`TinyDarknet`, ``"darknet19"`` -> :class:`Darknet19` (stride 32,
    default channels only)."""
    if arch == "tiny":
        return TinyDarknet(width, stride, channels)
    if arch == "darknet19":
        if stride != 32 or channels is not None:
            raise InputError("darknet19 has stride 32 and Darknet's channels (times width)")
        return Darknet19(width)
    raise InputError(f"unknown backbone {arch!r}; expected 'tiny' or 'darknet19'")
