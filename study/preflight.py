"""Checks of a study's perception before its first episode (``vlink run`` / ``experiment`` /
``demo``).

- The ``perception.detector`` section is typed, so it is validated at load even where the
  study runs the oracle (a misspelt key is refused, not saved with the run's config).
- A ``mode: tcp`` study reads only the rate, latency and transport keys of
  ``perception.detector`` (:data:`TCP_CLIENT_KEYS`); the others (model, tracking, faults)
  are ``vlink perceive``'s, and giving them to the study is refused.
- A ``mode: tcp`` detector serves one controller process (``workers`` 0 or 1:
  :func:`vlink.study.study.study_workers`) and needs its ``vlink perceive``
  answering: the study waits up to ``transport.connect_wait_s`` and stops with a
  ConfigError naming the address otherwise (it would run every episode blind: no frame
  arrives, every estimate is a dropout).
"""

from __future__ import annotations

import argparse
from typing import Any

from vlink.errors import ConfigError
from vlink.jobs import refuse_overrides
from vlink.runtime.config import TransportConfig, runtime_config


def check_study_perception(cfg: Any) -> None:
    """Run the checks above on a :class:`~vlink.controller.config.TeleopConfig`."""
    if cfg.perception_kind != "detector":
        return  # the typed detector section was validated at load, with its own keys only
    rc = runtime_config(cfg.perception)
    if rc.mode == "tcp":
        given = cfg.perception.detector.model_dump(exclude_unset=True)
        if ignored := sorted(_flat(given) - TCP_CLIENT_KEYS):
            raise ConfigError(
                f"perception.detector.{', perception.detector.'.join(ignored)}: with mode: tcp "
                "these are the perception server's; give them to `vlink perceive` "
                "(perception.KEY=...), where they act"
            )
        from vlink.study.study import study_workers  # pybullet: after the config

        study_workers(cfg)
        from vlink.runtime.perception import wait_for_server  # onnxruntime, pybullet: lazily

        wait_for_server(rc)


#: the perception.detector keys a ``mode: tcp`` study's own process reads; the others act in
#: ``vlink perceive`` (they had been taken and ignored without a word)
TCP_CLIENT_KEYS = frozenset({"mode", "rate_hz", "latency_s", "faults.extra_latency_s"}) | {
    f"transport.{k}" for k in TransportConfig.model_fields
}


def _flat(d: dict, prefix: str = "") -> set[str]:
    """The dotted keys of a nested mapping's leaves (``{"a": {"b": 1}}``: ``{"a.b"}``)."""
    out: set[str] = set()
    for k, v in d.items():
        key = f"{prefix}{k}"
        out |= _flat(v, key + ".") if isinstance(v, dict) and v else {key}
    return out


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
