"""COCO AP from COCOeval's precision array, and bootstrap intervals of it over the images.

AP of a class is the mean of COCOeval's interpolated precision over its 101 recall points
(and, for AP50-95, over the 10 IoU thresholds 0.50:0.05:0.95), at area "all" and the last
``maxDets`` (100); mAP is the same mean over every class at once, as
``COCOeval.summarize`` takes it.

**How far the AP of a split could move with other images.** The frames of a split are
independent draws (``vlink synth`` draws frame i from ``rng([seed, i])``), so the sampling
error of AP is estimated by resampling the images with replacement, B times, and taking the
central ``level`` of the B APs, bias-corrected (:func:`bc_band`; Efron and Tibshirani 1993,
ch. 13-14). pycocotools matches every (image, class) once (``COCOeval.evaluate``); a
resample only accumulates those per-image matches again in the resampled order
(``COCOeval.accumulate`` over a view of ``evalImgs``), so B resamples cost B accumulations,
not B evaluations.
"""

from __future__ import annotations

import contextlib
import copy
import io
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from vlink.errors import InputError


def ap_from_precision(precision: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(K,) AP50, (K,) AP50-95, mAP50, mAP50-95 of COCOeval's ``eval["precision"]``.

    ``precision``: (T, R, K, A, M) with -1 where a class has no true box (NaN then; the
    mAPs are NaN only where no class has one).
    """
    p = precision[:, :, :, 0, -1]  # area "all", the last maxDets
    K = p.shape[2]
    ap50, ap = np.full(K, np.nan), np.full(K, np.nan)
    for k in range(K):
        pk = p[:, :, k]
        if (pk > -1).any():
            ap[k] = pk[pk > -1].mean()
        if (pk[0] > -1).any():
            ap50[k] = pk[0][pk[0] > -1].mean()
    m, m50 = p[p > -1], p[0][p[0] > -1]
    return (
        ap50,
        ap,
        float(m50.mean()) if m50.size else np.nan,
        float(m.mean()) if m.size else np.nan,
    )


def resampled_precision(ev, idx: np.ndarray) -> np.ndarray:
    """COCOeval precision (T, R, K, 1, 1) of the images at positions ``idx`` of
    ``ev.params.imgIds`` (repeats allowed), area "all", the last ``maxDets``.

    ``ev``: a COCOeval after ``evaluate()``. ``ev`` itself is left as it was.
    """
    pe = ev._paramsEval
    n_img, n_area, n_cat = len(pe.imgIds), len(pe.areaRng), len(pe.catIds)
    idx = np.asarray(idx, dtype=np.int64)
    boot = copy.copy(ev)
    p = copy.copy(pe)
    p.imgIds = list(range(len(idx)))  # positions into the view below
    p.areaRng, p.areaRngLbl, p.maxDets = [pe.areaRng[0]], [pe.areaRngLbl[0]], [pe.maxDets[-1]]
    # evalImgs is laid out [category][area][image]; area 0 is "all"
    boot.evalImgs = [ev.evalImgs[k * n_area * n_img + i] for k in range(n_cat) for i in idx]
    boot.params = boot._paramsEval = p
    with contextlib.redirect_stdout(io.StringIO()):
        boot.accumulate()
    return boot.eval["precision"]


MIN_PRESENT = 0.95  #: a class drawn in fewer of the resamples than this gets no band


@dataclass(frozen=True)
class APIntervals:
    """Bias-corrected percentile-bootstrap intervals of AP over the images (module
    docstring); NaN where a class has no true box, or too few resamples drew one."""

    level: float  #: central fraction, e.g. 0.95
    resamples: int  #: B
    seed: int  #: of the resampling generator
    ap50: np.ndarray  #: (K, 2) low, high per class
    ap50_95: np.ndarray  #: (K, 2)
    map50: np.ndarray  #: (2,)
    map50_95: np.ndarray  #: (2,)
    present: np.ndarray  #: (K,) resamples that drew a true box of the class

    def to_dict(self, names: list[str]) -> dict:
        def pair(x):
            return [None if np.isnan(v) else float(v) for v in x]

        return {
            "level": self.level,
            "resamples": self.resamples,
            "seed": self.seed,
            "method": "bias-corrected percentile bootstrap over the images",
            "per_class": {
                n: {
                    "ap50": pair(self.ap50[k]),
                    "ap50_95": pair(self.ap50_95[k]),
                    "resamples_with_class": int(self.present[k]),
                }
                for k, n in enumerate(names)
            },
            "all": {"map50": pair(self.map50), "map50_95": pair(self.map50_95)},
        }


def bc_band(boot: np.ndarray, estimate: float, level: float) -> np.ndarray:
    """(2,) bias-corrected percentile interval of ``estimate`` from its (B,) resampled values.

    The percentile interval takes the ``(1 -+ level) / 2`` quantiles of the resampled values;
    COCO AP is biased under resampling (its precision envelope is a running maximum), so the
    quantiles are moved by ``z0 = Phi^-1(share of resampled values below the estimate)`` to
    ``Phi(2 z0 -+ z_level)`` (Efron and Tibshirani 1993, section 14.3). NaN values (a class
    not drawn) are left out; a band is NaN where fewer than ``MIN_PRESENT`` of B remain.
    """
    ok = boot[np.isfinite(boot)]
    if not np.isfinite(estimate) or ok.size < MIN_PRESENT * boot.size:
        return np.full(2, np.nan)
    share = (np.count_nonzero(ok < estimate) + 0.5 * np.count_nonzero(ok == estimate)) / ok.size
    share = min(max(share, 0.5 / ok.size), 1 - 0.5 / ok.size)
    nd = NormalDist()
    z0, z = nd.inv_cdf(share), nd.inv_cdf((1 + level) / 2)
    return np.quantile(ok, [nd.cdf(2 * z0 - z), nd.cdf(2 * z0 + z)])


def bootstrap_ap(ev, resamples: int, seed: int = 0, level: float = 0.95) -> APIntervals:
    """Intervals of AP over ``resamples`` resamples (with replacement) of ``ev``'s images.

    ``ev``: a COCOeval after ``evaluate()`` and ``accumulate()`` (its AP is the estimate).
    Deterministic for a given ``seed``.
    """
    if resamples < 1:
        raise InputError(f"bootstrap needs at least one resample, got {resamples}")
    if seed < 0:
        raise InputError(f"bootstrap seed must be >= 0, got {seed}")
    if not 0 < level < 1:
        raise InputError(f"bootstrap level must be in (0, 1), got {level}")
    rng = np.random.default_rng(seed)
    n = len(ev._paramsEval.imgIds)
    K = len(ev._paramsEval.catIds)
    ap50, ap = np.empty((resamples, K)), np.empty((resamples, K))
    m50, m = np.empty(resamples), np.empty(resamples)
    for b in range(resamples):
        prec = resampled_precision(ev, rng.integers(0, n, n))
        ap50[b], ap[b], m50[b], m[b] = ap_from_precision(prec)
    e50, e, em50, em = ap_from_precision(ev.eval["precision"])

    def bands(boot: np.ndarray, est: np.ndarray) -> np.ndarray:
        return np.array([bc_band(boot[:, k], est[k], level) for k in range(K)])

    return APIntervals(
        level,
        resamples,
        seed,
        bands(ap50, e50),
        bands(ap, e),
        bc_band(m50, em50, level),
        bc_band(m, em, level),
        np.isfinite(ap).sum(axis=0),
    )
