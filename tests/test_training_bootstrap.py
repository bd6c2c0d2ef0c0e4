"""Bootstrap intervals of COCO AP (vlink.training.ap_bootstrap): identities of the resampling
against pycocotools itself, then the intervals as ``vlink val`` reports them."""

from __future__ import annotations

import numpy as np
import pytest

from vlink.data.dataset import DatasetSplit
from vlink.detector.detection import Detection
from vlink.training.ap_bootstrap import ap_from_precision, bootstrap_ap, resampled_precision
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


def test_the_identity_resample_and_every_image_twice_give_cocoevals_own_ap(split):
    ev = coco_eval(_noisy(split), split)
    ap50, ap, m50, m = ap_from_precision(ev.eval["precision"])
    assert (m, m50) == pytest.approx((ev.stats[0], ev.stats[1]))
    n = len(split)
    for idx in (np.arange(n), np.repeat(np.arange(n), 2)):
        r50, r, rm50, rm = ap_from_precision(resampled_precision(ev, idx))
        assert r50 == pytest.approx(ap50) and r == pytest.approx(ap)
        assert (rm50, rm) == pytest.approx((m50, m))
    # a real resample moves AP, and leaves ev as it was
    other = ap_from_precision(resampled_precision(ev, np.random.default_rng(1).integers(0, n, n)))
    assert not np.allclose(other[1], ap)
    assert ap_from_precision(ev.eval["precision"])[1] == pytest.approx(ap)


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
    assert "95 % intervals over 300 resamples of the 40 images" in r.table()
    assert score(dets, split, 0.25).intervals is None

    oracle = [
        [Detection(lb.box_xyxy, 0.9, lb.class_id, lb.class_name) for lb in split.labels(i)]
        for i in range(len(split))
    ]
    perfect = score(oracle, split, 0.25, bootstrap=50).intervals
    assert perfect["all"]["map50_95"] == pytest.approx([1.0, 1.0])


def test_bootstrap_refuses_no_resample(split):
    ev = coco_eval(_noisy(split), split)
    with pytest.raises(ValueError, match="at least one resample"):
        bootstrap_ap(ev, 0)
