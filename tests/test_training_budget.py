"""``time_limit``'s epoch plan (training/budget.py), checked against brute force.

What a limited run does with the plan (it trains bit for bit as its replay, ``--resume``
keeps it) is tested in test_training_e2e.py, beside the other runs on synthesised frames.
"""

from __future__ import annotations

import itertools

import pytest

from vlink.training.budget import (
    EPOCH_OVERHEAD_S,
    MARGIN,
    StepClock,
    must_stop,
    n_validations,
    plan_epochs,
    projected_seconds,
)


def test_validations_are_every_nth_epoch_and_the_last():
    for epochs, every in itertools.product(range(1, 21), range(1, 7)):
        brute = sum(1 for e in range(1, epochs + 1) if e % every == 0 or e == epochs)
        assert n_validations(epochs, every) == brute, (epochs, every)


@pytest.mark.parametrize("step_s", [0.05, 0.25, 0.585, 2.0])
@pytest.mark.parametrize("limit_min", [0.5, 5, 30, 120])
def test_plan_is_the_largest_epoch_count_that_fits(step_s, limit_min):
    limit_s, requested, spe, every = limit_min * 60, 15, 400, 5
    args = (12.0, 31, spe, step_s, 15.0, every)  # now, steps done, S, t_step, t_val, val_every

    def projected(k):
        return projected_seconds(k, *args)

    e = plan_epochs(limit_s, requested, projected)
    assert 1 <= e <= requested
    fits = [k for k in range(1, requested + 1) if projected_seconds(k, *args) <= MARGIN * limit_s]
    assert e == (max(fits) if fits else 1)
    if e < requested:  # one more would overrun
        assert projected_seconds(e + 1, *args) > MARGIN * limit_s
    # a longer limit never plans fewer epochs
    assert plan_epochs(2 * limit_s, requested, projected) >= e


def test_projection_adds_steps_validations_and_epoch_overheads():
    base = projected_seconds(1, 0.0, 0, 10, 0.0, 0.0, 1)  # one epoch's overhead only
    assert projected_seconds(4, 5.0, 10, 10, 0.5, 3.0, 2) == pytest.approx(
        5.0 + 30 * 0.5 + 2 * 3.0 + 4 * base
    )
    # one-off seconds still to come (the rest of the first epoch's image decoding)
    assert projected_seconds(4, 5.0, 10, 10, 0.5, 3.0, 2, once_s=40.0) == pytest.approx(
        projected_seconds(4, 5.0, 10, 10, 0.5, 3.0, 2) + 40.0
    )
    run = (0.0, 0, 100, 1.0, 10.0, 5)  # 100 steps of 1 s an epoch, validation 10 s
    decoded = plan_epochs(1000, 15, lambda k: projected_seconds(k, *run))
    to_decode = plan_epochs(1000, 15, lambda k: projected_seconds(k, *run, once_s=200.0))
    assert (decoded, to_decode) == (9, 7)


def test_step_clock_leaves_out_decoding_and_the_compiling_first_step():
    clock = StepClock(100.0, decode_s=0.0)
    clock.tick(160.0, decode_s=5.0)  # first step: compiles (60 s) and decodes (5 s)
    assert clock.step_s() == pytest.approx(55.0)  # the only step: its own time
    for k in range(1, 6):
        # each later step: 0.7 s of wall time, of which 0.2 s decoding new images
        clock.tick(160.0 + 0.7 * k, decode_s=5.0 + 0.2 * k)
    assert clock.step_s() == pytest.approx(0.5)
    with pytest.raises(ValueError):
        StepClock(0.0).step_s()


def test_stop_when_one_more_epoch_would_end_past_the_limit():
    assert not must_stop(1000, False, next_epoch_s=200, val_s=20, limit_s=1800)
    assert must_stop(1600, False, next_epoch_s=200, val_s=20, limit_s=1800)
    # the epoch that has just ended still validates: going on costs that validation too
    assert not must_stop(1540, False, next_epoch_s=200, val_s=30, limit_s=1800)
    assert must_stop(1540, True, next_epoch_s=200, val_s=30, limit_s=1800)


@pytest.mark.parametrize("every", [1, 2, 5])
def test_runs_that_keep_their_pace_never_end_past_the_limit(every):
    """Simulated timelines: epochs of the length the stop rule assumes, validations every
    ``every`` epochs and at the end; whatever the lengths, the run ends within the limit
    unless its first epoch alone overruns it."""
    limit = 1800.0
    for epoch_s, val_s in itertools.product([37.0, 150.0, 199.0, 410.0, 900.0], [0.0, 13.0, 31.0]):
        t, epochs = 0.0, 40
        for e in range(1, epochs + 1):
            t += epoch_s
            validates = e % every == 0
            last = e == epochs or must_stop(t, validates, epoch_s, val_s, limit)
            t += (val_s if validates or last else 0.0) + EPOCH_OVERHEAD_S
            if last:
                break
        first_alone = epoch_s + val_s + EPOCH_OVERHEAD_S
        assert t <= limit or (e == 1 and first_alone > limit), (epoch_s, val_s, e, t)
        # and it stops only when another epoch, validated, would not have fitted
        assert e == epochs or t + epoch_s + val_s + EPOCH_OVERHEAD_S > limit
