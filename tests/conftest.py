"""Shared test helpers."""

from __future__ import annotations

import numpy as np
import pytest


def _unmatched(a: list, b: list, score_tol: float, box_tol: float) -> list:
    """Detections of ``a`` with no detection of ``b`` of the same class, score and box.

    Order is not compared: two boxes of near-equal score may swap places between backends.
    """
    return [
        x
        for x in a
        if not any(
            x.class_id == y.class_id
            and abs(x.score - y.score) < score_tol
            and np.allclose(x.box_xyxy, y.box_xyxy, atol=box_tol)
            for y in b
        )
    ]


@pytest.fixture
def assert_same_detections():
    """``check(a, b, score_tol, box_tol)``: the two detection lists are one set, both ways."""

    def check(a: list, b: list, score_tol: float, box_tol: float) -> None:
        assert len(a) == len(b)
        assert not _unmatched(a, b, score_tol, box_tol)
        assert not _unmatched(b, a, score_tol, box_tol)

    return check
