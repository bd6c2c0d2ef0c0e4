"""A participant's session: the plan's trials in order, the NASA-TLX after each condition,
every result saved as it comes, resumable.

For each condition of the participant's order: its practice trials, then its recorded
trials, each through ``run_trial(spec) -> TrialRecord`` and saved at once
(:meth:`StudyStore.save_trial`); then the NASA-TLX through ``ask_tlx(condition, records)``
(the browser form for a person, the answer model for a simulated participant), saved at
once. A trial or TLX whose file exists is not run again: a session killed mid-trial
resumes at that trial, having lost only it.
"""

from __future__ import annotations

from collections.abc import Callable

from vlink.userstudy.protocol import TrialSpec
from vlink.userstudy.store import StudyStore, TrialRecord
from vlink.userstudy.tlx import TLXAnswer


def pending(store: StudyStore, pid: str) -> tuple[list[TrialSpec], list[str]]:
    """The trials and TLX conditions of ``pid`` not yet saved."""
    plan = store.plan(pid)
    trials = [t for t in plan.trials if not store.trial_path(pid, t.key).exists()]
    tlx = [c for c in plan.order if not store.tlx_path(pid, c).exists()]
    return trials, tlx


def run_session(
    store: StudyStore,
    pid: str,
    run_trial: Callable[[TrialSpec], TrialRecord],
    ask_tlx: Callable[[str, list[TrialRecord]], TLXAnswer],
    on_trial: Callable[[TrialRecord], None] | None = None,
) -> dict[str, int]:
    """Run what is left of ``pid``'s session (module docstring); counts of what this call
    ran: ``{"trials": n, "tlx": m}``."""
    plan = store.plan(pid)
    ran = {"trials": 0, "tlx": 0}
    for cond in plan.order:
        for spec in (t for t in plan.trials if t.condition == cond):
            if store.trial_path(pid, spec.key).exists():
                continue
            rec = run_trial(spec)
            store.save_trial(rec)
            ran["trials"] += 1
            if on_trial is not None:
                on_trial(rec)
        if not store.tlx_path(pid, cond).exists():
            recorded = [r for r in store.trials(pid) if r.condition == cond and not r.practice]
            store.save_tlx(pid, cond, ask_tlx(cond, recorded))
            ran["tlx"] += 1
    return ran
