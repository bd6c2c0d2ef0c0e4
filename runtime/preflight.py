"""Checks of a study's perception before its first episode (``vlink run`` / ``experiment`` /
``demo``).

- The ``perception.detector`` section is validated even where the study runs the oracle: a
  misspelt key would otherwise be saved silently with the run's config.
- A ``mode: tcp`` detector serves one controller process (``workers`` 0 or 1:
  :func:`vlink.controller.study.study_workers`) and needs its ``vlink perceive``
  answering: the study waits up to ``transport.connect_wait_s`` and stops with a
  ConfigError naming the address otherwise (it would run every episode blind: no frame
  arrives, every estimate is a dropout).
"""

from __future__ import annotations

import argparse
from typing import Any

from vlink.config import validate_config
from vlink.controller.study import study_workers
from vlink.jobs import refuse_overrides
from vlink.runtime.config import RuntimePerceptionConfig, runtime_config


def check_study_perception(cfg: Any) -> None:
    """Run the checks above on a :class:`~vlink.controller.config.TeleopConfig`."""
    if cfg.perception_kind != "detector":
        if cfg.perception.detector:  # its own keys only: the oracle's rate and delay are not its
            validate_config(
                RuntimePerceptionConfig, dict(cfg.perception.detector), source="perception.detector"
            )
        return
    rc = runtime_config(cfg.perception)
    if rc.mode == "tcp":
        study_workers(cfg)
        from vlink.runtime.perception import wait_for_server  # onnxruntime, pybullet: lazily

        wait_for_server(rc)


def refuse_detector_keys(args: argparse.Namespace, cfg: Any) -> None:
    """ConfigError where a study of the oracle perception was given ``perception.detector.*``
    overrides (a model, faults), which it would silently ignore: the user meant the detector."""
    if cfg.perception_kind != "detector":
        refuse_overrides(
            args,
            {"perception.detector"},
            "these set the detector perception, but this study's perception is the oracle, "
            "which would ignore them: give --perception detector",
        )
