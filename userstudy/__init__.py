"""vlink.userstudy: the paper's study with people (Sec. 4.2, 5), as a kit.

Setup and protocol (:class:`UserStudyConfig`, :func:`make_plan`: counterbalanced order,
goals drawn per trial), the study folder (:class:`StudyStore`: per participant, atomic,
resumable), sessions (:func:`run_session`), the NASA-TLX (:class:`TLXAnswer`, the browser
form :class:`TLXForm`, the answer model :func:`simulated_tlx`), the analysis
(:func:`analyze`, the mixed models :func:`fit_emm`, the report and Figs. 9-11), and the
human-operator model for simulated studies (:class:`HumanOperator`, calibrated by
:func:`calibrate`). The job: ``vlink study``. See docs/userstudy.md.

Importing this package loads nothing heavy: the names below are loaded on first use.
"""

from __future__ import annotations

from vlink.lazy import lazy_exports

_EXPORTS = {
    "UserStudyConfig": "vlink.userstudy.config",
    "HumanModelConfig": "vlink.userstudy.config",
    "make_plan": "vlink.userstudy.protocol",
    "balanced_latin_square": "vlink.userstudy.protocol",
    "StudyStore": "vlink.userstudy.store",
    "TrialRecord": "vlink.userstudy.store",
    "run_session": "vlink.userstudy.session",
    "TLXAnswer": "vlink.userstudy.tlx",
    "TLXForm": "vlink.userstudy.form",
    "simulated_tlx": "vlink.userstudy.answers",
    "analyze": "vlink.userstudy.analysis",
    "relative_change": "vlink.userstudy.analysis",
    "fit_emm": "vlink.userstudy.mixed",
    "HumanOperator": "vlink.userstudy.human",
    "calibrate": "vlink.userstudy.calibrate",
    "analyze_folder": "vlink.userstudy.simulated",
    "simulate_sessions": "vlink.userstudy.simulated",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
