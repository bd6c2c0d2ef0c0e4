"""The one registry of frame sources: ``type:`` -> (config class, factory).

Each source is one module of this package with a config class (a :class:`vlink.config.
Config` whose ``type`` is a one-value ``Literal`` naming it) and a source class with
``from_config(cfg, rng)``. :data:`SOURCES` registers them, here and nowhere else; the type
of a job's ``source:`` key, :data:`FrameSourceConfig`, is the union of the registered
configs chosen by ``type``, so a ``type:`` that is not registered fails at load with the
names that are.

>>> SOURCES.names()
['kinect_sim', 'replay_dataset', 'replay_lerobot', 'realsense']
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated, Any, Union

import numpy as np
from pydantic import Discriminator, Tag

from vlink.config import Config
from vlink.registry import Registry
from vlink.runtime.sources.kinect_sim import KinectSimConfig, KinectSimSource
from vlink.runtime.sources.protocol import FrameSource
from vlink.runtime.sources.realsense import RealSenseConfig, RealSenseSource
from vlink.runtime.sources.replay_dataset import ReplayDatasetConfig, ReplayDatasetSource
from vlink.runtime.sources.replay_lerobot import ReplayLeRobotConfig, ReplayLeRobotSource

#: every frame source vlink ships; a new one is one module and one line here
SOURCES: Registry[FrameSource] = Registry("frame source")
SOURCES.register(KinectSimConfig, KinectSimSource.from_config)
SOURCES.register(ReplayDatasetConfig, ReplayDatasetSource.from_config)
SOURCES.register(ReplayLeRobotConfig, ReplayLeRobotSource.from_config)
SOURCES.register(RealSenseConfig, RealSenseSource.from_config)


def config_union(registry: Registry[FrameSource]) -> Any:
    """The registered configs of ``registry`` as one pydantic union, chosen by ``type``."""
    tagged = tuple(Annotated[registry.config_class(n), Tag(n)] for n in registry.names())
    return Annotated[Union[tagged], Discriminator(_type_of)]  # noqa: UP007


def _type_of(v: Any) -> str | None:
    """The ``type`` of a source config or mapping (None where it has none)."""
    return v.get("type") if isinstance(v, Mapping) else getattr(v, "type", None)


#: the type of a job's ``source:`` key: one of the registered configs, chosen by ``type``
FrameSourceConfig = config_union(SOURCES)


def make_frame_source(
    cfg: Config | Mapping[str, Any], rng: np.random.Generator | None = None
) -> FrameSource:
    """The registered source of ``cfg`` (a config, or a mapping with ``type``), not yet
    opened; ``rng`` seeds a simulated source's noise (default: seed 0). An unknown ``type``
    or a bad key is one ConfigError line."""
    parsed = SOURCES.parse(cfg)
    return SOURCES.make(parsed, rng if rng is not None else np.random.default_rng(0))
