"""The wall-clock limit of a training run (``time_limit``, minutes): how many epochs fit.

A run with a limit times its first steps and, before its learning-rate warm-up ends, fixes
the number of epochs E it trains, the largest that fits:

    E* = max{ E <= epochs :
              t + t_once + (E S - s) t_step + V(E) t_val + E t_epoch <= MARGIN * limit }

t: seconds since the run started (earlier processes of a resumed run included); t_once the
one-off seconds still to come (decoding the images of the first epoch not yet in the
cache); S steps per epoch, s steps done; t_step the median seconds of a step once the
network is compiled, without image decoding; V(E) the validations of an E-epoch run (every
``val_every`` epochs and after the last); t_val one validation, from a few validation
images timed when the plan is made; t_epoch the checkpoints and curves of an epoch.
E* >= 1: a limit too short for one epoch still trains one (and says so).

The learning rate's warm-up is linear in the step and does not depend on the number of
epochs, and the plan is made at the latest one step after the warm-up's last (the
learning rate of the next step is then set again from the planned length), so a run that
planned E* epochs trains exactly as ``epochs=E* time_limit=null`` would: on the same
machine bit for bit, on another (its precision may differ) with the same schedule. If
the machine slows down afterwards, the run ends early at an epoch boundary rather than
overrun the limit, with the final validation and checkpoints of a last epoch.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable
from dataclasses import dataclass

from vlink.errors import InputError

MARGIN = 0.98  #: plan to finish at this fraction of the limit (the process start, imports)
PLAN_STEPS = 30  #: timed steps (after the first, which compiles) before the plan is made
EPOCH_OVERHEAD_S = 1.0  #: checkpoints + results.csv + curves.png of one epoch [s]
COCOEVAL_S = 2.0  #: pycocotools' matching and accumulation of one validation [s]


def n_validations(epochs: int, val_every: int) -> int:
    """Validations of an ``epochs``-epoch run: every ``val_every`` epochs and after the last."""
    return epochs // val_every + (epochs % val_every != 0)


def projected_seconds(
    epochs: int,
    now_s: float,
    steps_done: int,
    steps_per_epoch: int,
    step_s: float,
    val_s: float,
    val_every: int,
    once_s: float = 0.0,
) -> float:
    """Seconds from the run's start to the end of an ``epochs``-epoch run (the sum above)."""
    remaining = max(0, epochs * steps_per_epoch - steps_done)
    return (
        now_s
        + once_s
        + remaining * step_s
        + n_validations(epochs, val_every) * val_s
        + epochs * EPOCH_OVERHEAD_S
    )


def plan_epochs(limit_s: float, requested: int, projected: Callable[[int], float]) -> int:
    """E*: the most epochs, at most ``requested`` and at least 1, that end within the limit.

    ``projected(E)``: seconds from the run's start to the end of an E-epoch run (e.g.
    ``projected_seconds`` with all but its first argument bound).
    """
    for e in range(requested, 0, -1):
        if projected(e) <= MARGIN * limit_s:
            return e
    return 1


def must_stop(
    now_s: float, validates_now: bool, next_epoch_s: float, val_s: float, limit_s: float
) -> bool:
    """Whether one more epoch would end past the limit.

    Asked when an epoch's steps are done, before its own validation (``validates_now``) and
    checkpoints: going on costs those, the next epoch's steps, and its final validation and
    checkpoints.
    """
    pending = (val_s if validates_now else 0.0) + EPOCH_OVERHEAD_S
    return now_s + pending + next_epoch_s + val_s + EPOCH_OVERHEAD_S > limit_s


class StepClock:
    """Seconds of the steady steps: each step's wall time less the image decoding in it.

    ``tick(now, decode_s)`` after each step: ``now`` from the same clock as the run's, and
    ``decode_s`` the seconds the dataset spent decoding uncached images so far. The first
    step (it compiles the network) is left out while there are others.
    """

    def __init__(self, now: float, decode_s: float = 0.0) -> None:
        self._last, self._decode = now, decode_s
        self.steps: list[float] = []

    def tick(self, now: float, decode_s: float = 0.0) -> None:
        self.steps.append(max(0.0, (now - self._last) - (decode_s - self._decode)))
        self._last, self._decode = now, decode_s

    def step_s(self) -> float:
        """Median seconds of a steady step (the first step's if it is the only one)."""
        if not self.steps:
            raise InputError("no step timed yet")
        return statistics.median(self.steps[1:] or self.steps)


@dataclass(frozen=True)
class EpochPlan:
    """What a time-limited run decided, for its log and checkpoint."""

    epochs: int  #: epochs it trains
    requested: int  #: the config's ``epochs``
    limit_s: float
    step_s: float
    val_s: float
    projected_s: float  #: projected seconds of the run with ``epochs``

    def message(self) -> str:
        head = (
            f"time_limit {self.limit_s / 60:g} min: {self.step_s * 1000:.0f} ms a step, "
            f"{self.val_s:.0f} s a validation"
        )
        if self.projected_s > MARGIN * self.limit_s:
            return (
                f"{head}; not even 1 epoch fits (about {self.projected_s / 60:.1f} min), training 1"
            )
        if self.epochs == self.requested:
            return f"{head}; all {self.epochs} epochs fit (about {self.projected_s / 60:.1f} min)"
        return (
            f"{head}; {self.epochs} of {self.requested} epochs fit (about "
            f"{self.projected_s / 60:.1f} min), training {self.epochs} "
            f"(the same run, into a new --out: epochs={self.epochs} time_limit=null; "
            f"all {self.requested}: time_limit=null)"
        )
