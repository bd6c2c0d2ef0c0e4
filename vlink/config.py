"""Typed configs: YAML file + ``key.sub=value`` overrides -> a validated, frozen model.

Every job's config is a :class:`Config` subclass (pydantic v2): unknown keys are
forbidden, values are validated once at load, and the model is frozen afterwards.
A bad key or value raises :class:`~vlink.errors.ConfigError` naming the key's dotted
path and what it accepts, before any work starts.

>>> from pydantic import Field
>>> class Cam(Config):
...     fx: float = Field(365.0, gt=0)
>>> class Job(Config):
...     cam: Cam = Cam()
...     frames: int = 10
>>> load_config(Job, None, ["cam.fx=360", "frames=4"]).cam.fx
360.0
"""

from __future__ import annotations

import difflib
import os
import types
from pathlib import Path
from typing import Annotated, Any, TypeVar, Union, get_args, get_origin

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError, ValidationInfo, field_validator

from vlink.errors import ConfigError
from vlink.io import not_a_file, write_text

C = TypeVar("C", bound="Config")


class Config(BaseModel):
    """Base of every vlink config: strict keys, validated on assignment, frozen, finite
    (NaN and inf are refused for every float: no vlink key means "none" by them)."""

    model_config = ConfigDict(
        extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False
    )

    @field_validator("*", mode="before")
    @classmethod
    def _no_bool_for_number(cls, value: Any, info: ValidationInfo) -> Any:
        """Refuse a boolean where a number goes: pydantic takes ``True`` as 1, so
        ``limit=yes`` (a YAML boolean, as are on/off/true/false) would mean ``limit=1``."""
        field = cls.model_fields.get(info.field_name or "")
        if field is not None and _bool_for_number(field.annotation, value):
            raise ConfigError(
                "a number is expected, not a boolean (yes/no/on/off/true/false are YAML booleans)"
            )
        return value

    def to_yaml(self) -> str:
        """The fully resolved config as YAML (every key, defaults included)."""
        return yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False)

    def save(self, path: str | os.PathLike[str]) -> None:
        """Atomically write :meth:`to_yaml` to ``path``."""
        write_text(path, self.to_yaml())


def parse_override(item: str) -> tuple[list[str], Any]:
    """Split ``"a.b.c=value"`` into ``(["a", "b", "c"], value)``.

    The value is read as a YAML scalar or flow collection, so ``3``, ``0.5``,
    ``false``, ``null``, ``[1, 2]`` and ``{a: 1}`` mean what they look like;
    anything else stays a string.
    """
    key, sep, raw = item.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ConfigError(f"override {item!r} is not of the form key.sub=value")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    return key.split("."), value


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Return a copy of ``data`` with each ``key.sub=value`` set (nested dicts made as needed)."""
    out: dict[str, Any] = _deepcopy(data)
    for item in overrides:
        path, value = parse_override(item)
        node = out
        for i, part in enumerate(path[:-1]):
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            elif not isinstance(child, dict):
                where = ".".join(path[: i + 1])
                raise ConfigError(f"override {item!r}: {where} is a value, not a section")
            node = child
        node[path[-1]] = value
    return out


def read_yaml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a YAML mapping from ``path``; an empty file is an empty mapping."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file {str(p)!r} {not_a_file(p)}")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ConfigError(
            f"config file {str(p)!r} is not a text file (a model or data file given as CONFIG?)"
        ) from None
    except yaml.YAMLError as e:
        where = getattr(e, "problem_mark", None)
        at = f" at line {where.line + 1}, column {where.column + 1}" if where else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ConfigError(f"config file {str(p)!r} is not valid YAML{at}: {problem}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {str(p)!r} must hold a mapping, not {type(data).__name__}")
    return data


def load_config(
    cls: type[C],
    path: str | os.PathLike[str] | None,
    overrides: list[str] | None = None,
    *,
    overrides_are: str = "key=value overrides",
) -> C:
    """Load ``cls`` from the YAML at ``path`` (None: defaults only) plus ``overrides``;
    ``overrides_are`` names them in errors (a job's flags become overrides too)."""
    data = read_yaml(path) if path is not None else {}
    data = apply_overrides(data, list(overrides or []))
    if path:
        source = str(path) + (f" + {overrides_are}" if overrides else "")
    else:
        source = overrides_are if overrides else "defaults"
    return validate_config(cls, data, source=source)


def validate_config(cls: type[C], data: dict[str, Any], *, source: str = "config") -> C:
    """Validate a plain mapping into ``cls``; errors name the dotted key path."""
    try:
        return cls.model_validate(data)
    except ValidationError as e:
        raise ConfigError(format_validation_error(e, source, cls)) from None


def format_validation_error(
    e: ValidationError, source: str, cls: type[BaseModel] | None = None
) -> str:
    """One line per problem: ``<source>: key.path: message (got value)``.

    An unknown key names the nearest key of its section (``did you mean `epochs`?``, a hint:
    nothing is corrected) and lists the keys the section accepts.
    """
    lines = []
    errors = e.errors()
    for err in errors:
        n = len(err["loc"])
        inner = [o for o in errors if len(o["loc"]) > n and o["loc"][:n] == err["loc"]]
        if err["type"] == "too_short" and inner:  # a consequence of its items' own errors
            continue
        loc = ".".join(str(p) for p in err["loc"])
        if err["type"] == "extra_forbidden":
            known = _fields_at(cls, err["loc"][:-1]) if cls is not None else None
            near = difflib.get_close_matches(str(err["loc"][-1]), known or [], n=1)
            msg = "unknown key" + (f" (did you mean `{near[0]}`?)" if near else "")
            msg += f"; accepted: {', '.join(known)}" if known else ""
        else:
            msg = err["msg"].removeprefix("Value error, ")
        got = err.get("input")
        quiet = isinstance(got, dict) or err["type"] == "missing" or "got " in msg
        shown = "" if quiet else f" (got {got!r})"
        lines.append(f"{loc}: {msg}{shown}" if loc else f"{msg}{shown}")
    head = f"invalid {source}: " if len(lines) == 1 else f"invalid {source}:\n  "
    return head + "\n  ".join(lines)


def _fields_at(cls: type[BaseModel], loc: tuple[Any, ...]) -> list[str] | None:
    """Field names of the nested model that ``loc`` points into, if it is one."""
    model: Any = cls
    for part in loc:
        fields = getattr(model, "model_fields", None)
        if fields is None or part not in fields:
            return None
        model = fields[part].annotation
    fields = getattr(model, "model_fields", None)
    return list(fields) if fields else None


_NUMBERS = (int, float)


def _bool_for_number(tp: Any, value: Any) -> bool:
    """Whether ``value`` holds a bool where type ``tp`` takes a number and no bool (in a
    list, tuple or dict of numbers too)."""
    origin, args = get_origin(tp), get_args(tp)
    if origin is Annotated:
        return _bool_for_number(args[0], value)
    if isinstance(value, bool):
        if tp in _NUMBERS:
            return True
        if origin in (Union, types.UnionType):
            return any(a in _NUMBERS for a in args) and all(
                a in _NUMBERS or a is type(None) for a in args
            )
        return False
    if isinstance(value, (list, tuple)) and origin in (list, tuple) and args:
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            return any(_bool_for_number(a, v) for a, v in zip(args, value, strict=False))
        return any(_bool_for_number(args[0], v) for v in value)
    if isinstance(value, dict) and origin is dict and len(args) == 2:
        return any(_bool_for_number(args[1], v) for v in value.values())
    return False


def _deepcopy(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _deepcopy(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_deepcopy(v) for v in obj]
    return obj
