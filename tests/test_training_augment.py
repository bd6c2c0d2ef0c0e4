"""Augmentation moves the boxes with the pixels (flip, scale, translate, crop) and repeats."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vlink.training.augment import AugmentConfig, augment, build_augment

torch.set_num_threads(1)


def _disc_image(w=200, h=160, cx=60.0, cy=50.0, r=18.0):
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.full((h, w, 3), 60, np.uint8)
    m = (xx + 0.5 - cx) ** 2 + (yy + 0.5 - cy) ** 2 <= r * r
    img[m] = (20, 40, 230)
    vs, us = np.nonzero(m)
    return img, np.array([[us.min(), vs.min(), us.max() + 1, vs.max() + 1]], float)


def _tight_box(img):
    blue = (img[..., 2] > 150) & (img[..., 0] < 100)
    vs, us = np.nonzero(blue)
    return np.array([us.min(), vs.min(), us.max() + 1, vs.max() + 1], float)


def test_flip_mirrors_the_box_exactly():
    img, box = _disc_image()
    cfg = AugmentConfig(hue=0, saturation=0, value=0, flip_lr=1.0, scale=(1, 1), translate=0)
    out, b, extra = augment(build_augment(cfg), img, box, np.array([[2.0, 0.0]]), 0, cfg)
    w = img.shape[1]
    assert np.allclose(b[0], [w - box[0, 2], box[0, 1], w - box[0, 0], box[0, 3]])
    assert np.allclose(b[0], _tight_box(out))
    assert extra.tolist() == [[2.0, 0.0]]


@pytest.mark.parametrize("seed", range(6))
def test_affine_box_stays_tight_on_the_moved_disc(seed):
    img, box = _disc_image()
    cfg = AugmentConfig(hue=0.0, saturation=0.0, value=0.0, scale=(0.7, 1.4), translate=0.2)
    out, b, extra = augment(build_augment(cfg), img, box, np.array([[0.0, 0.0]]), seed, cfg)
    if len(b) == 0:  # moved out of the frame: dropped with its per-box values
        assert len(extra) == 0
        return
    # the transformed box matches the disc's pixels to interpolation accuracy
    assert np.abs(b[0] - _tight_box(out)).max() <= 2.0


def test_box_moved_out_of_frame_is_dropped_and_runs_repeat():
    img, box = _disc_image(cx=20, cy=20, r=10)
    cfg = AugmentConfig(scale=(1.0, 1.0), translate=0.45, flip_lr=0.0)
    t = build_augment(cfg)
    runs = [augment(t, img, box, np.array([[1.0, 0.0]]), s, cfg) for s in range(40)]
    assert any(len(r[1]) == 0 for r in runs)  # some shifts push the small disc out
    again = augment(t, img, box, np.array([[1.0, 0.0]]), 7, cfg)
    assert np.array_equal(again[0], runs[7][0]) and np.array_equal(again[1], runs[7][1])


def test_hsv_jitter_keeps_blue_blue():
    img, box = _disc_image()
    cfg = AugmentConfig(flip_lr=0.0, scale=(1, 1), translate=0)
    for s in range(5):
        out, b, _ = augment(build_augment(cfg), img, box, np.zeros((1, 2)), s, cfg)
        cx, cy = 60, 50
        r, g, bl = out[cy, cx].astype(int)
        assert bl > r and bl > g
        assert np.allclose(b, box)


def test_hsv_jitter_scales_value_and_saturation_by_its_gains():
    """V = max(R, G, B) scales by 1 + g_v and S by 1 + g_s, the gains drawn from the seed's
    generator as hsv_jitter draws them (uint8 rounding of the HSV round trip aside); gains
    of 0 give the image back."""
    img, box = _disc_image()
    cfg = AugmentConfig(flip_lr=0.0, scale=(1, 1), translate=0)
    vs = []
    for seed in range(6):
        out, _, _ = augment(build_augment(cfg), img, box, np.zeros((1, 2)), seed, cfg)
        gains = (cfg.hue, cfg.saturation, cfg.value)
        _, gs, gv = np.random.default_rng(seed).uniform(-1, 1, 3) * gains
        px = out[50, 60].astype(float)  # the disc's centre, (20, 40, 230) before
        assert px.max() == pytest.approx(min(230 * (1 + gv), 255), abs=2)
        s_in = 1 - 20 / 230
        assert (px.max() - px.min()) / px.max() == pytest.approx(min(s_in * (1 + gs), 1), abs=0.02)
        assert out[5, 150].max() == pytest.approx(60 * (1 + gv), abs=2)  # the grey background
        vs.append(px.max())
    assert np.ptp(vs) > 20  # the seeds draw different exposures
    off = cfg.model_copy(update={"hue": 0.0, "saturation": 0.0, "value": 0.0})
    out, _, _ = augment(build_augment(off), img, box, np.zeros((1, 2)), 0, off)
    assert np.abs(out.astype(int) - img).max() <= 2  # HSV round trip of uint8


def test_affine_maps_pixel_edges_exactly_at_three_times_zoom():
    """A 20x20 px block zoomed 3x about the centre: its edges land on the mapped box to the
    pixel (the half-pixel term of cv2's centre-indexed matrix is 1 px at s = 3)."""
    img = np.full((160, 200, 3), 60, np.uint8)
    img[70:90, 90:110] = (20, 40, 230)
    box = np.array([[90.0, 70.0, 110.0, 90.0]])
    cfg = AugmentConfig(hue=0, saturation=0, value=0, flip_lr=0, scale=(3, 3), translate=0)
    out, b, _ = augment(build_augment(cfg), img, box, np.zeros((1, 2)), 0, cfg)
    assert np.allclose(b[0], [70.0, 50.0, 130.0, 110.0])  # c + 3 (p - c), c = (100, 80)
    assert np.array_equal(_tight_box(out), b[0])
