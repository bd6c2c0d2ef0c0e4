"""The flags of a study job that cut it into shards and pick where its episodes run.

``--shard i/n`` (read as ``vlink synth`` reads it: :func:`vlink.data.synth_job.parse_shard`),
``--backend local|ray`` and ``--address`` (a Ray cluster's). None of them changes an
episode's bytes (:mod:`vlink.study.pool`, :mod:`vlink.study.store`). A light module: the
jobs read their flags before pybullet is imported.
"""

from __future__ import annotations

import argparse
import socket
from typing import Literal

from vlink.data.synth_job import parse_shard
from vlink.errors import ConfigError

Backend = Literal["local", "ray"]
BACKENDS: tuple[Backend, ...] = ("local", "ray")


def add_scale_flags(p: argparse.ArgumentParser) -> None:
    """Add ``--shard``, ``--backend`` and ``--address`` to a study job's parser."""
    p.add_argument("--shard", default="0/1",
                   help="i/n: run the scenes with index %% n == i (then vlink merge)")  # fmt: skip
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="where episodes run: local processes (default) or Ray tasks")  # fmt: skip
    p.add_argument("--address", help="the Ray cluster to run on (with --backend ray)")


def scale_kwargs(args: argparse.Namespace) -> dict:
    """The flags' values as :func:`vlink.study.study.run_study`'s keywords."""
    if args.address is not None and args.backend != "ray":
        raise ConfigError("--address names a Ray cluster: give it with --backend ray")
    if args.backend == "ray":  # before any work: one line where Ray is missing or unreachable
        import_ray()
        if args.address and args.address != "auto":
            check_ray_address(args.address)
    return {"shard": parse_shard(args.shard), "backend": args.backend, "address": args.address}


def import_ray():
    """The ``ray`` module, or one line saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "--backend ray needs Ray, which is not installed: pip install -e '.[ray]' (or make ray)"
        ) from None
    return ray


def check_ray_address(address: str, timeout_s: float = 5.0) -> None:
    """ConfigError in one line where nothing listens at ``address`` (``host:port`` or
    ``ray://host:port``): Ray itself keeps trying to connect for minutes."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s).close()
    except ValueError:
        raise ConfigError(f"--address {address!r}: give host:port or ray://host:port") from None
    except OSError as e:
        raise ConfigError(f"no Ray cluster at --address {address!r} ({e.strerror or e})") from None


def shard_note(shard: tuple[int, int]) -> str | None:
    """The closing line of a shard's run (None for a whole study)."""
    if shard[1] == 1:
        return None
    return f"shard {shard[0]}/{shard[1]} done: run the others, then `vlink merge OUT DIR...`"
