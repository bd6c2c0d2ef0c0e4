"""Bootstrap intervals of COCO AP (vlink.training.ap_bootstrap): identities of the resampling
against pycocotools itself, then the intervals as ``vlink val`` reports them."""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest

from vlink.data.dataset import DatasetSplit
from vlink.detector.detection import Detection
from vlink.training.ap_bootstrap import (
    ap_from_precision,
    bc_band,
    bootstrap_ap,
    resampled_precision,
)
from vlink.training.evaluate import coco_eval, score
from vlink.training.toy_data import write_toy_split


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    root = tmp_path_factory.mktemp("boot") / "test"
    return DatasetSplit(write_toy_split(root, 40, np.random.default_rng(5), crowd_every=6))


def _noisy(split: DatasetSplit, seed: int = 0) -> list[list[Detection]]:
    """Boxes off by a few pixels, some balls missed or misnamed, some clutter."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(len(split)):
        ds = []
        for lb in split.labels(i):
            if rng.random() < 0.15:
                continue
            cls = lb.class_id if rng.random() < 0.9 else int(rng.integers(0, 4))
            box = lb.box_xyxy + rng.normal(0, 2.0, 4)
            ds.append(Detection(box, float(rng.uniform(0.2, 1)), cls, split.class_names[cls]))
        c = rng.uniform(10, 180, 2)
        cls = int(rng.integers(0, 4))
        ds.append(
            Detection(np.r_[c, c + 15.0], float(rng.uniform(0, 0.6)), cls, split.class_names[cls])
        )
        out.append(ds)
    return out


def _reference_precision(ev, split: DatasetSplit, dets, idx: np.ndarray) -> np.ndarray:
    """COCOeval's own precision (T, R, K) on a dataset that holds the images at positions
    ``idx`` of ``ev``'s image list as new images, in that order, repeats included."""
    import json

    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    data = json.loads(split.annotation_file.read_text())
    pos_of = {img["id"]: i for i, img in enumerate(split.images)}
    by_img: dict[int, list] = {}
    for a in data["annotations"]:
        by_img.setdefault(a["image_id"], []).append(a)
    images, anns, results = [], [], []
    for j, pos in enumerate(idx):
        old_id = ev._paramsEval.imgIds[pos]
        src = next(img for img in data["images"] if img["id"] == old_id)
        images.append({**src, "id": j + 1})
        anns += [
            {**a, "id": len(anns) + n + 1, "image_id": j + 1}
            for n, a in enumerate(by_img.get(old_id, []))
        ]
        for d in dets[pos_of[old_id]]:
            x1, y1, x2, y2 = (float(v) for v in d.box_xyxy)
            results.append(
                {
                    "image_id": j + 1,
                    "category_id": split.category_ids[d.class_id],
                    "bbox": [x1, y1, x2 - x1, y2 - y1],
                    "score": float(d.score),
                }
            )
    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO()
        gt.dataset = {"images": images, "annotations": anns, "categories": data["categories"]}
        gt.createIndex()
        ref = COCOeval(gt, gt.loadRes(results), "bbox")
        ref.params.imgIds = [img["id"] for img in images]
        ref.evaluate()
        ref.accumulate()
    return ref.eval["precision"][:, :, :, 0, -1]


@pytest.mark.parametrize("limit", [None, 25])
def test_a_resample_is_cocoevals_own_precision_on_the_resampled_images(split, limit):
    dets = _noisy(split)[:limit]
    ev = coco_eval(dets, split)
    n = len(dets)
    rng = np.random.default_rng(limit or 0)
    for idx in (
        np.arange(n),
        np.repeat(np.arange(n), 2),
        rng.integers(0, n, n),
        rng.integers(0, n, n),
    ):
        got = resampled_precision(ev, idx)[:, :, :, 0, 0]
        assert np.array_equal(got, _reference_precision(ev, split, dets, idx))
    # the identity resample and every image twice: COCOeval's own AP, to the last digit
    ap50, ap, m50, m = ap_from_precision(ev.eval["precision"])
    assert (m, m50) == (ev.stats[0], ev.stats[1])
    for idx in (np.arange(n), np.repeat(np.arange(n), 2)):
        r50, r, rm50, rm = ap_from_precision(resampled_precision(ev, idx))
        assert np.array_equal(r50, ap50) and np.array_equal(r, ap) and (rm50, rm) == (m50, m)
    assert ap_from_precision(ev.eval["precision"])[1] == pytest.approx(ap)  # ev untouched


def test_the_bias_correction_and_the_rare_class_rule():
    rng = np.random.default_rng(0)
    sym = np.concatenate([0.5 + (d := rng.normal(0, 0.02, 500)), 0.5 - d])  # symmetric
    assert bc_band(sym, 0.5, 0.95) == pytest.approx(np.quantile(sym, [0.025, 0.975]))
    # resampled values mostly above the estimate (AP's envelope bias): the band moves down
    high = 0.51 + rng.normal(0, 0.02, 1000)
    assert np.all(bc_band(high, 0.5, 0.95) < np.quantile(high, [0.025, 0.975]))
    absent = high.copy()
    absent[:60] = np.nan  # the class drawn in 94 % of the resamples: no band
    assert np.isnan(bc_band(absent, 0.5, 0.95)).all()
    assert np.isfinite(bc_band(absent[20:], 0.5, 0.95)).all()  # in 96 %: a band
    assert np.isnan(bc_band(high, float("nan"), 0.95)).all()  # no true box: no band


def test_intervals_hold_the_estimate_are_seeded_and_collapse_for_an_oracle(split):
    dets = _noisy(split)
    r = score(dets, split, 0.25, bootstrap=300, bootstrap_seed=3)
    iv = r.intervals
    assert iv["resamples"] == 300 and iv["level"] == 0.95
    for c in r.per_class:
        lo, hi = iv["per_class"][c.name]["ap50_95"]
        assert lo < c.ap50_95 < hi and hi - lo < 0.5
    lo, hi = iv["all"]["map50_95"]
    assert lo < r.map50_95 < hi
    assert score(dets, split, 0.25, bootstrap=300, bootstrap_seed=3).intervals == iv
    assert score(dets, split, 0.25, bootstrap=300, bootstrap_seed=4).intervals != iv
    assert (
        "95 % intervals (bias-corrected bootstrap) over 300 resamples of the 40 images" in r.table()
    )
    assert score(dets, split, 0.25).intervals is None

    oracle = [
        [Detection(lb.box_xyxy, 0.9, lb.class_id, lb.class_name) for lb in split.labels(i)]
        for i in range(len(split))
    ]
    perfect = score(oracle, split, 0.25, bootstrap=50).intervals
    assert perfect["all"]["map50_95"] == pytest.approx([1.0, 1.0])


def test_bootstrap_refuses_bad_arguments_and_says_why_it_has_no_band(split):
    ev = coco_eval(_noisy(split), split)
    with pytest.raises(ValueError, match="at least one resample"):
        bootstrap_ap(ev, 0)
    with pytest.raises(ValueError, match="seed must be >= 0"):
        bootstrap_ap(ev, 10, seed=-1)
    nothing = score([[] for _ in range(len(split))], split, 0.25, bootstrap=100)
    assert "no bootstrap intervals: no detection" in nothing.table()
