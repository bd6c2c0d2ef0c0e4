"""A resolved config as YAML with the comments of its keys (``vlink config JOB``).

A key's comment is its ``#:`` comment in the config class's source (the lines above the
field, or the end of its line), else the field's ``description``; a section starts with
its class's docstring. The dotted keys in the config class's ``unread_keys`` (a section's
keys that the job does not read, and refuses where given) are left out. The text reads
back as the same config:

>>> from pydantic import Field
>>> from vlink.config import Config
>>> class Job(Config):
...     '''A job.'''
...     frames: int = Field(10, ge=1, description="how many frames")
>>> print(commented_yaml(Job()), end="")
# A job.
# how many frames
frames: 10
"""

from __future__ import annotations

import inspect
import re
from functools import cache
from typing import Any

import yaml
from pydantic import BaseModel

_COMMENT = re.compile(r"^    #: ?(.*)$")
_FIELD = re.compile(r"^    (\w+)\s*:")
_TRAILING = re.compile(r"#: ?(.*)$")


@cache
def field_comments(cls: type[BaseModel]) -> dict[str, str]:
    """``{field: comment}`` of ``cls`` and its bases, from their ``#:`` comments (or the
    fields' descriptions); a field without either is absent."""
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not (isinstance(klass, type) and issubclass(klass, BaseModel)):
            continue
        try:
            source = inspect.getsource(klass)
        except (OSError, TypeError):  # a class made at run time: no source to read
            continue
        out.update(_comments_in(source))
    for name, field in cls.model_fields.items():
        if name not in out and field.description:
            out[name] = field.description
    return {k: v for k, v in out.items() if k in cls.model_fields}


def _comments_in(source: str) -> dict[str, str]:
    out: dict[str, str] = {}
    pending: list[str] = []
    for line in source.splitlines():
        if m := _COMMENT.match(line):
            pending.append(m.group(1).strip())
            continue
        m = _FIELD.match(line)
        if m and not line.lstrip().startswith(("def ", "@", "class ")):
            trailing = _TRAILING.search(line)
            text = " ".join([*pending, trailing.group(1).strip() if trailing else ""]).strip()
            if text:
                out[m.group(1)] = text
        if line.strip():
            pending = []
    return out


def commented_yaml(cfg: BaseModel) -> str:
    """``cfg`` in full (every key, defaults included) as YAML, each key under its comment."""
    lines: list[str] = []
    data = cfg.model_dump(mode="json")
    for dotted in getattr(type(cfg), "unread_keys", ()):
        *parents, last = dotted.split(".")
        node = data
        for part in parents:
            node = node.get(part, {})
        node.pop(last, None)
    _emit(cfg, data, 0, lines, header=True)
    return "\n".join(lines) + "\n"


def _emit(cfg: BaseModel, data: dict[str, Any], depth: int, lines: list[str], header: bool):
    pad = "  " * depth
    doc = type(cfg).__dict__.get("__doc__") if header else None
    if doc:
        paragraph = inspect.cleandoc(doc).split("\n\n")[0]
        lines += [f"{pad}# {line}".rstrip() for line in paragraph.splitlines()]
    comments = field_comments(type(cfg))
    for name, value in data.items():
        child = getattr(cfg, name, None)
        section = isinstance(child, BaseModel) and isinstance(value, dict) and value
        comment = comments.get(name) or (_summary(type(child)) if section else None)
        if comment:
            lines.append(f"{pad}# {comment}")
        if section:
            lines.append(f"{pad}{name}:")
            _emit(child, value, depth + 1, lines, header=False)
            continue
        lines.append(f"{pad}{name}: {_flow(value)}")


def _summary(cls: type) -> str | None:
    """The first line of a config class's own docstring (None: it has none)."""
    doc = cls.__dict__.get("__doc__")
    return inspect.cleandoc(doc).splitlines()[0] if doc else None


def _flow(value: Any) -> str:
    """``value`` as one line of YAML (flow style: ``[1, 2]``, ``{a: 1}``, quoted as needed)."""
    text = yaml.safe_dump(value, default_flow_style=True, width=10**6, allow_unicode=True)
    return text.removesuffix("\n").removesuffix("\n...").strip()
