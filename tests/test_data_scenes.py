"""The record of the scenes a model was trained on (vlink.data.scenes): ranges, JSON round trip."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from vlink.data.scenes import check_record, count_in, describe, record_of, to_ranges


def test_ranges_cover_exactly_the_frames_given():
    rng = np.random.default_rng(0)
    for _ in range(50):
        frames = set(rng.integers(0, 60, rng.integers(0, 40)).tolist())
        ranges = to_ranges(frames)
        covered = [f for a, b in ranges for f in range(a, b)]
        assert covered == sorted(frames)  # sorted, disjoint, nothing added
        assert all(b < c for (_, b), (c, _) in itertools.pairwise(ranges))  # merged
    assert to_ranges([9, 3, 4, 5, 4]) == [[3, 6], [9, 10]]
    assert to_ranges([]) == []


def test_a_record_survives_json_and_counts_what_it_holds():
    record = record_of([(2, 7), (0, 1), (0, 0), (2, 9), (0, 2)])
    assert record == {"0": [[0, 3]], "2": [[7, 8], [9, 10]]}
    assert check_record(json.loads(json.dumps(record))) == record
    assert count_in(record, 2, [6, 7, 8, 9]) == 2 and count_in(record, 1, [0, 1]) == 0
    assert describe(record) == "seed 0 frames 0-2; seed 2 frames 7, 9"


@pytest.mark.parametrize(
    ("obj", "says"),
    [
        ([[0, 1]], "expected an object"),
        ({"x": [[0, 1]]}, "seed 'x' is not a whole number"),
        ({"0": [0, 1]}, r"seed 0: 0 is not a range"),
        ({"0": [[3, 2]]}, r"seed 0: \[3, 2\] is not a range"),
        ({"0": [[-1, 2]]}, r"seed 0: \[-1, 2\] is not a range"),
        ({"0": [[True, 2]]}, r"seed 0: \[True, 2\] is not a range"),
        ({"0": {"a": 1}}, "expected a list of"),
    ],
)
def test_a_malformed_record_is_refused_naming_the_part(obj, says):
    with pytest.raises(ValueError, match=says):
        check_record(obj)
