"""NASA-TLX: ratings, the 15 pairs, weights, overall workload, and the answer model."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vlink.errors import VlinkError
from vlink.userstudy.answers import simulated_tlx
from vlink.userstudy.config import AnswerModelConfig
from vlink.userstudy.store import TrialRecord
from vlink.userstudy.tlx import PAIRS, SUBSCALES, TLXAnswer, TLXError, pair_key, pair_order


def _answer(ratings, winners):
    return TLXAnswer(
        dict(zip(SUBSCALES, ratings, strict=True)),
        {pair_key(a, b): (a if w else b) for (a, b), w in zip(PAIRS, winners, strict=True)},
    )


def test_fifteen_pairs_each_once():
    assert len(PAIRS) == 15
    keys = {pair_key(a, b) for a, b in PAIRS}
    assert len(keys) == 15 and all(a != b for a, b in PAIRS)


@given(st.integers(0, 2**32 - 1))
@settings(max_examples=30, deadline=None)
def test_pair_order_is_a_permutation_with_sides(seed):
    order = pair_order(np.random.default_rng(seed))
    assert sorted(pair_key(a, b) for a, b in order) == sorted(pair_key(a, b) for a, b in PAIRS)


def test_pair_order_is_random_and_seeded():
    a = pair_order(np.random.default_rng(1))
    assert a == pair_order(np.random.default_rng(1))
    orders = {tuple(pair_order(np.random.default_rng(s))) for s in range(20)}
    assert len(orders) == 20
    assert a != list(PAIRS)


@given(
    st.lists(st.integers(0, 20), min_size=6, max_size=6),
    st.lists(st.booleans(), min_size=15, max_size=15),
)
@settings(max_examples=60, deadline=None)
def test_weights_sum_to_15_and_overall_is_the_weighted_mean(marks, winners):
    ans = _answer([5 * m for m in marks], winners)
    w = ans.weights
    assert sum(w.values()) == 15 and all(0 <= v <= 5 for v in w.values())
    by_hand = 0.0
    for (a, b), win in zip(PAIRS, winners, strict=True):  # each win carries its subscale's rating
        by_hand += ans.ratings[a if win else b]
    assert ans.overall == pytest.approx(by_hand / 15)


def test_a_known_answer():
    ratings = [70, 20, 50, 30, 60, 80]
    # mental beats everything, physical loses everything, the rest by SUBSCALES order
    winners = [True] * 15
    ans = _answer(ratings, winners)
    assert ans.weights == {
        "mental": 5,
        "physical": 4,
        "temporal": 3,
        "performance": 2,
        "effort": 1,
        "frustration": 0,
    }
    assert ans.overall == pytest.approx((5 * 70 + 4 * 20 + 3 * 50 + 2 * 30 + 1 * 60) / 15)
    assert TLXAnswer.from_dict(ans.to_dict()) == TLXAnswer(ans.ratings, ans.choices, ())


@pytest.mark.parametrize("bad", [105, -5, 42, 7.5, "50", True, None])
def test_a_rating_out_of_range_is_refused_naming_it(bad):
    ratings = dict.fromkeys(SUBSCALES, 50)
    ratings["effort"] = bad
    with pytest.raises(TLXError, match="effort") as e:
        TLXAnswer(ratings, {pair_key(a, b): a for a, b in PAIRS})
    assert isinstance(e.value, VlinkError) and "\n" not in str(e.value)


def test_missing_and_foreign_pairs_are_refused():
    ratings = dict.fromkeys(SUBSCALES, 50)
    choices = {pair_key(a, b): a for a, b in PAIRS}
    del choices[pair_key("mental", "effort")]
    with pytest.raises(TLXError, match="missing: 1 of 15"):
        TLXAnswer(ratings, choices)
    choices[pair_key("mental", "effort")] = "physical"
    with pytest.raises(TLXError, match="not one of the pair"):
        TLXAnswer(ratings, choices)
    with pytest.raises(TLXError, match="missing for"):
        TLXAnswer({"mental": 50}, {pair_key(a, b): a for a, b in PAIRS})


def _records(n, collided, time_s):
    return [
        TrialRecord(
            "P",
            "skilled",
            "without",
            i,
            False,
            "red_ball",
            i,
            "human",
            True,
            int(i < collided),
            time_s,
            0.1,
            0.6,
        )
        for i in range(n)
    ]


def test_the_answer_model_gives_valid_answers_that_follow_the_trials():
    cfg = AnswerModelConfig(participant_sigma=0.0, answer_sigma=0.0)

    def fill(collided, t, skill="skilled", seed=0):
        return simulated_tlx(
            cfg,
            skill,
            _records(4, collided, t),
            150.0,
            np.random.default_rng([seed, 0]),
            np.random.default_rng([seed, 1]),
        )

    calm, rough = fill(0, 30.0), fill(4, 60.0)
    for a in (calm, rough):
        assert sum(a.weights.values()) == 15
        assert all(v % 5 == 0 and 0 <= v <= 100 for v in a.ratings.values())
        assert sorted(pair_key(*p) for p in a.order) == sorted(pair_key(*p) for p in PAIRS)
    assert rough.ratings["frustration"] > calm.ratings["frustration"]
    assert rough.ratings["temporal"] > calm.ratings["temporal"]
    assert fill(0, 30.0, "non-skilled").raw > calm.raw
    assert fill(0, 30.0, seed=5).order != calm.order


def test_the_package_exports_every_listed_name():
    import vlink.userstudy as us

    assert us.__all__ == sorted(us.__all__)
    for name in us.__all__:
        assert getattr(us, name) is not None
    with pytest.raises(AttributeError, match=r"vlink\.userstudy"):
        _ = us.no_such_name
