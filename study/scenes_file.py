"""Explicit scenes (``vlink run --scenes FILE``): a JSON or YAML file, read and validated once.

    scenes:
      - name: ball above the path            # optional, kept in the results
        start: [0.41, -0.41, 0.45]            # tool point, world frame [m]
        goal: [0.526, 0.245, 0.45]
        obstacles:
          - {center: [0.47, -0.08, 0.62], radius: 0.06}
          - {center: [0.50, 0.00, 0.30], radius: 0.05, velocity: [0.0, -0.1, 0.0]}  # m/s

Every problem is one line naming the file and the entry (``scenes[2].obstacles[0].radius``):
an unreadable or unparsable file, no top-level ``scenes`` list, an empty one, a missing key,
a NaN, a negative radius. Whether the arm can start each scene is the study's check
(:func:`vlink.study.study.check_scenes`), made before any episode runs.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from vlink.errors import ConfigError
from vlink.study.config import SceneSpec, TeleopConfig


def read_scenes_file(path: str | os.PathLike[str]) -> list[Any]:
    """The ``scenes`` list of the file at ``path`` (not yet validated)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        why = e.strerror if isinstance(e, OSError) and e.strerror else type(e).__name__
        raise ConfigError(f"scenes file {str(p)!r} cannot be read: {why}") from None
    try:
        data = json.loads(text) if p.suffix.lower() == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ConfigError(f"scenes file {str(p)!r} is not valid JSON or YAML: {first}") from None
    if not isinstance(data, dict) or "scenes" not in data:
        raise ConfigError(f"scenes file {str(p)!r} needs a top-level key 'scenes' (a list)")
    scenes = data["scenes"]
    if not isinstance(scenes, list):
        raise ConfigError(f"scenes file {str(p)!r}: 'scenes' must be a list of scenes")
    if not scenes:
        raise ConfigError(f"scenes file {str(p)!r}: 'scenes' is empty")
    return scenes


def _where(loc: tuple[Any, ...]) -> str:
    out = "scenes"
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else f".{part}"
    return out


def load_scenes(path: str | os.PathLike[str]) -> tuple[SceneSpec, ...]:
    """The validated scenes of the file at ``path`` (module docstring)."""
    specs = []
    for i, raw in enumerate(read_scenes_file(path)):
        try:
            specs.append(SceneSpec.model_validate(raw))
        except ValidationError as e:
            err = e.errors()[0]
            msg = err["msg"].removeprefix("Value error, ")
            if err["type"] == "missing":
                msg = "missing key"
            elif err["type"] == "extra_forbidden":
                msg = "unknown key"
            raise ConfigError(
                f"scenes file {str(path)!r}: {_where((i, *err['loc']))}: {msg}"
            ) from None
    return tuple(specs)


def with_scenes(cfg: TeleopConfig, path: str | os.PathLike[str]) -> TeleopConfig:
    """``cfg`` running one episode per scene of the file at ``path``."""
    specs = load_scenes(path)
    data = cfg.model_dump(mode="json")
    data.update(scenes=[s.model_dump(mode="json") for s in specs], episodes=len(specs))
    try:
        return TeleopConfig.model_validate(data)
    except ValidationError as e:
        msg = e.errors()[0]["msg"].removeprefix("Value error, ")
        raise ConfigError(f"scenes file {str(path)!r}: {msg}") from None
