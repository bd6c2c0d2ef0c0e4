"""One registry per kind of part: a typed config chosen by ``type:``, one factory.

A kind of part (a robot, a master device, a frame source, an operator, a perception, a
localisation method) keeps a :class:`Registry`. Each entry is a frozen config class whose
``type`` field is a one-value ``Literal`` naming the entry, and the factory that builds the
part from it. Entries are registered explicitly, in one module per kind, which the
registry test reads; nothing fills up as a side effect of an import elsewhere.

An entry: ``class KinematicRobotConfig(Config): type: Literal["kinematic_iiwa"] =
"kinematic_iiwa"``, then ``ROBOTS.register(KinematicRobotConfig, KinematicRobot.from_config)``;
``ROBOTS.make(ROBOTS.parse({"type": "kinematic_iiwa"}), ...)`` builds one, and an unknown
``type`` is one ConfigError line naming the registered ones.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Generic, TypeVar

from pydantic import ValidationError

from vlink.config import Config
from vlink.errors import ConfigError

C = TypeVar("C", bound=Config)
T = TypeVar("T")


def type_name(config_cls: type[Config]) -> str:
    """The ``type`` of an entry's config class: its field's default, a one-value Literal."""
    field = config_cls.model_fields.get("type")
    if field is None or not isinstance(field.default, str):
        raise TypeError(f"{config_cls.__name__} needs type: Literal[name] = name")
    return field.default


class Registry(Generic[T]):
    """Entries of one kind of part, by the ``type`` of their config."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: dict[str, tuple[type[Config], Callable[..., T]]] = {}

    def register(self, config_cls: type[C], factory: Callable[..., T]) -> None:
        """Add an entry; its name is ``config_cls``'s ``type`` literal (once only)."""
        name = type_name(config_cls)
        if name in self._entries:
            raise TypeError(f"{self.kind} type {name!r} registered twice")
        self._entries[name] = (config_cls, factory)

    def names(self) -> list[str]:
        """Registered names, in registration order."""
        return list(self._entries)

    def config_class(self, name: str) -> type[Config]:
        """The config class registered as ``name``; ConfigError naming the choices."""
        try:
            return self._entries[name][0]
        except KeyError:
            raise ConfigError(
                f"unknown {self.kind} type {name!r}; registered: {', '.join(self._entries)}"
            ) from None

    def parse(self, data: Mapping[str, Any] | Config | str) -> Config:
        """Validate ``data`` (a mapping with ``type``, a config, or a bare type name) into
        its entry's frozen config; one-line ConfigError on an unknown type or a bad key."""
        if isinstance(data, Config):
            self.config_class(getattr(data, "type", ""))
            return data
        if isinstance(data, str):
            data = {"type": data}
        if not isinstance(data, Mapping) or "type" not in data:
            raise ConfigError(f"a {self.kind} config needs a 'type:' ({', '.join(self._entries)})")
        cls = self.config_class(str(data["type"]))
        try:
            return cls.model_validate(dict(data))
        except ValidationError as e:
            err = e.errors()[0]
            where = ".".join(str(x) for x in err["loc"])
            raise ConfigError(f"{self.kind} {data['type']!r}: {where}: {err['msg']}") from None

    def make(self, cfg: Config, *args: Any, **kwargs: Any) -> T:
        """Build the part from its config (extra arguments go to the factory)."""
        cls, factory = self._entries[type_name(type(cfg))] if hasattr(cfg, "type") else (None, None)
        if factory is None or not isinstance(cfg, cls):
            raise ConfigError(f"not a {self.kind} config: {type(cfg).__name__}")
        return factory(cfg, *args, **kwargs)
