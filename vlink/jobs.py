"""What every ``vlink <job>`` shares: ``[CONFIG] [key=value ...]`` parsing and a closing summary.

A job module (``vlink.data.synth_job`` and friends) has a docstring with example
command lines, a typed config, a plain ``run(cfg, ...)`` that tests call, and
``main(argv)`` for the console, built on :func:`job_parser` and :func:`resolve_config`.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import multiprocessing.context
import os
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TypeVar

from vlink.assets import given_or_shipped, shipped
from vlink.config import Config, load_config, parse_override
from vlink.errors import ConfigError

C = TypeVar("C", bound=Config)


def worker_context() -> multiprocessing.context.BaseContext:
    """The start method of every vlink worker pool: ``forkserver``, else ``spawn``; never
    ``fork``, which a process that has rendered through EGL cannot survive
    (:mod:`vlink.data.render`)."""
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def worker_pool(
    workers: int, initializer: Callable[..., None], initargs: tuple = ()
) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes (:func:`worker_context`), each running
    ``initializer(*initargs)`` first, and each ending itself within a second of this process
    ending, even when it is killed (SIGKILL): no worker (with its memory and pybullet
    clients) is left blocked on its task queue."""
    return ProcessPoolExecutor(
        workers, worker_context(), _start_worker, (os.getpid(), initializer, initargs)
    )


def _start_worker(job_pid: int, initializer: Callable[..., None], initargs: tuple) -> None:
    import threading
    import time

    def watch() -> None:
        while True:
            time.sleep(0.5)
            try:
                os.kill(job_pid, 0)
            # the job is gone (or another user's process has its pid): nobody reads this
            # worker's results
            except (ProcessLookupError, PermissionError):
                os._exit(1)

    threading.Thread(target=watch, name="vlink-job-watch", daemon=True).start()
    initializer(*initargs)


def default_path(rel: str) -> Path:
    """A shipped file (``configs/...``, ``models/...``) by its repository-relative path,
    from the installed package data (:func:`vlink.assets.shipped`), from any folder."""
    return shipped(rel)


class JobParser(argparse.ArgumentParser):
    """argparse for a job line: flags anywhere, CONFIG before the ``key=value`` overrides
    (``vlink train CONFIG --data D --out R epochs=60``). Plain ``parse_args`` stops
    collecting positionals at the first flag and calls what follows unrecognised, so
    ``parse_args`` here is argparse's ``parse_intermixed_args``."""

    def parse_args(self, args=None, namespace=None):  # type: ignore[override]
        args = list(sys.argv[1:] if args is None else args)
        return self.parse_intermixed_args(self.lerobot_overrides(args), namespace)

    def lerobot_overrides(self, args: list[str]) -> list[str]:
        """``args`` with LeRobot's ``--key.sub=value`` form as ``key.sub=value``, where the
        parser takes overrides and ``--key`` is none of its flags (nor the start of one:
        argparse's abbreviations stay argparse's). Items after ``--`` are left as they are."""
        if not any(a.dest == "rest" for a in self._actions):
            return args
        out = []
        for i, item in enumerate(args):
            if item == "--":
                return out + args[i:]
            flag, eq, _ = item.partition("=")
            if (
                eq
                and flag.startswith("--")
                and len(flag) > 2
                and not any(o.startswith(flag) for o in self._option_string_actions)
            ):
                item = item[2:]
            out.append(item)
        return out

    def error(self, message: str):  # type: ignore[override]
        """argparse's one-line usage error; an unrecognised ``--key VALUE`` (a space, not
        ``=``) is told how a config key is set."""
        if message.startswith("unrecognized arguments") and any(
            a.dest == "rest" for a in self._actions
        ):
            message += " (a config key is set as key=value or --key=value)"
        super().error(message)

    def add_argument(self, *names, **kwargs):  # type: ignore[override]
        """A flag's value may not be empty: ``--out "$OUT"`` with OUT unset would otherwise
        mean the current folder (``Path("")`` is ``.``)."""
        if names and names[0].startswith("-") and kwargs.get("action") in (None, "store"):
            kwargs["type"] = _not_empty(kwargs.get("type", str))
        return super().add_argument(*names, **kwargs)


def _not_empty(convert):
    def checked(text: str):
        if text == "":
            raise argparse.ArgumentTypeError("empty value (an unset shell variable?)")
        return convert(text)

    checked.__name__ = getattr(convert, "__name__", "value")  # argparse's "invalid int value"
    return checked


def job_parser(prog: str, doc: str | None, default_config: str | None) -> JobParser:
    """A :class:`JobParser` taking ``[CONFIG] [key=value ...]`` as positionals."""
    p = JobParser(
        prog=f"vlink {prog}",
        description=(doc or "").strip().split("\n\n")[0],
        epilog=(doc or "").strip().partition("\n\n")[2] or None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    help_cfg = "YAML config" + (f" (default: {default_config})" if default_config else "")
    p.add_argument(
        "rest",
        nargs="*",
        metavar="[CONFIG] [key.sub=value ...]",
        help=help_cfg + ", then overrides of its keys",
    )
    p.set_defaults(_default_config=default_config)
    return p


def shipped_or_given(path: Path) -> Path:
    """``path`` as given; a relative ``configs/...`` one that is not there but names a
    shipped config (``configs/sim/teleop.yaml`` run from outside the repository) is that
    file, and the job says so in one line (:func:`vlink.assets.given_or_shipped`)."""
    return given_or_shipped(path, "config")


def split_rest(rest: list[str], default_config: str | None) -> tuple[Path | None, list[str]]:
    """Split trailing positionals into the config path (first non-``=`` item) and overrides."""
    config: Path | None = None
    overrides: list[str] = []
    for i, item in enumerate(rest):
        if "=" in item:
            overrides.append(item)
        elif i == 0:
            config = shipped_or_given(Path(item))
        else:
            raise ConfigError(
                f"unexpected argument {item!r}: the config path comes first, "
                "then overrides of the form key.sub=value"
            )
    if config is None and default_config is not None:
        config = default_path(default_config)
    return config, overrides


def path_flags(**flags: object) -> list[str]:
    """``key="value"`` overrides of the path flags given (None: not given), each value a
    quoted YAML string, so that it is read back exactly as typed: unquoted, ``--out "val
    #1.json"`` would read ``val`` (a YAML comment), ``--out null`` the default and ``--out
    2024-01-01`` a date."""
    return [
        f"{k}={json.dumps(os.fspath(v), ensure_ascii=False)}"  # no surrogate pairs: 😀 as is
        for k, v in flags.items()
        if v is not None
    ]


def resolve_config(cls: type[C], args: argparse.Namespace, extra: list[str] | None = None) -> C:
    """Load the job's config from ``args.rest``, then apply ``extra`` overrides (from flags).

    A key set both by a flag and by a ``key=value`` override to different values is a
    ConfigError (which one the user meant is unknown).
    """
    path, overrides = split_rest(args.rest, args._default_config)
    extra = list(extra or [])
    _refuse_repeats(overrides)
    given = _overrides_by_key(overrides)
    for dotted, (_, value) in _overrides_by_key(extra).items():
        if dotted in given and not _same(given[dotted][1], value):
            raise ConfigError(
                f"{given[dotted][0]!r} and the flag that sets {dotted} ({value!r}) disagree: "
                "give one"
            )
    named = [n for n, items in (("key=value overrides", overrides), ("flags", extra)) if items]
    try:
        return load_config(cls, path, overrides + extra, overrides_are=" and ".join(named))
    except ConfigError:
        if path is not None and (whose := _whose_config(path, cls)):
            raise ConfigError(
                f"CONFIG {str(path)!r} is a config of {whose}, not of this job: give this "
                "job's own (its --help names the default) or none"
            ) from None
        raise


def _whose_config(path: Path, cls: type[Config]) -> str | None:
    """The job whose config ``path`` holds, where most of its top-level keys are not
    ``cls``'s and all of them are that job's (a synth config given to train, say)."""
    import yaml

    try:
        keys = set(yaml.safe_load(path.read_text(encoding="utf-8")) or {})
    except (OSError, UnicodeDecodeError, yaml.YAMLError, TypeError):
        return None
    if not keys or len(keys - set(cls.model_fields)) * 2 < len(keys):
        return None
    for other, what in _output_configs():
        if other is not cls and keys <= set(other.model_fields):
            return what.removeprefix("a ").rsplit(" ", 1)[0]  # "a vlink synth dataset"
    return None


def _output_configs() -> list[tuple[type[Config], str]]:
    """:data:`OUTPUT_CONFIGS` as (config class, what its folder is), imported on use."""
    import importlib

    out = []
    for name, what in OUTPUT_CONFIGS.items():
        module, _, qualname = name.partition(":")
        out.append((getattr(importlib.import_module(module), qualname), what))
    return out


def _overrides_by_key(items: list[str]) -> dict[str, tuple[str, object]]:
    """``{"a.b": (item, value)}`` of ``key=value`` items (the last one of a key wins)."""
    out = {}
    for item in items:
        key, value = parse_override(item)
        out[".".join(key)] = (item, value)
    return out


def _refuse_repeats(items: list[str]) -> None:
    """ConfigError where two ``key=value`` items set one key, or one sets a key inside
    another's (``a.b=1`` and ``a={b: 2}``): which one the user meant is unknown."""
    seen: dict[str, str] = {}
    for item in items:
        key = ".".join(parse_override(item)[0])
        for k, first in seen.items():
            if key == k or key.startswith(k + ".") or k.startswith(key + "."):
                raise ConfigError(
                    f"overrides {first!r} and {item!r} both set {min(k, key, key=len)}: give one"
                )
        seen[key] = item


def _same(a: object, b: object) -> bool:
    """Whether an override's value and a flag's are the same setting: equal, or the same path
    written two ways (``./d/test`` and ``d/test/``; argparse's Path flags drop both)."""
    if isinstance(a, str) and isinstance(b, str):
        return os.path.normpath(a) == os.path.normpath(b)
    return a == b


def refuse_overrides(args: argparse.Namespace, keys: set[str], why: str) -> None:
    """ConfigError where the user set any of ``keys`` (or a key below one: ``a.b`` is below
    ``a``) with a ``key=value`` override that the job would ignore (``why`` says what the
    job does instead)."""
    _, overrides = split_rest(args.rest, args._default_config)
    given = sorted(
        k
        for k in _overrides_by_key(overrides)
        if any(k == s or k.startswith(s + ".") for s in keys)
    )
    if given:
        raise ConfigError(f"{', '.join(given)}: {why}")


#: the configs that jobs save as OUT/config.yaml, and what such a folder is
OUTPUT_CONFIGS: dict[str, str] = {
    "vlink.data.config:SynthConfig": "a vlink synth dataset",
    "vlink.training.config:TrainConfig": "a vlink train run",
    "vlink.localizer.eval_job:EvalLocConfig": "a vlink eval-loc report",
    "vlink.study.config:TeleopConfig": "a vlink run or experiment study",
}


def check_job_output(out: str | os.PathLike[str], cls: type[Config]) -> None:
    """ConfigError where ``out`` holds a config.yaml that another job saved there (it would be
    replaced by ``cls``'s, and that folder's own job could no longer resume or read it).

    A folder in a dataset split (one holding annotations.json and rgb/, as vlink synth
    writes them, or a folder under one) is refused too: a split keeps no config.yaml of its
    own. A config.yaml that is ``cls``'s, or no job's that vlink knows (an older version's,
    say), is left to be replaced, as a rerun replaces its own."""
    import yaml
    from pydantic import ValidationError

    from vlink.io import split_holding

    if (folder := split_holding(out)) is not None:
        raise ConfigError(
            f"{str(out)!r} is in the dataset split {str(folder)!r} (its annotations.json), "
            "not this job's output folder: give another --out"
        )
    path = Path(out) / "config.yaml"
    if not path.is_file():
        return
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return
    if not isinstance(data, dict):
        return

    def fits(other: type[Config]) -> bool:
        try:
            other.model_validate(data)
        except ValidationError:
            return False
        return True

    if fits(cls):
        return
    for other, what in _output_configs():
        if not issubclass(cls, other) and fits(other):
            raise ConfigError(
                f"{str(out)!r} is {what} (its config.yaml), not this job's output folder: "
                "give another --out"
            )


def print_summary(title: str, outputs: dict[str, str | Path], headline: dict[str, object]) -> None:
    """Every job ends by printing where its outputs are and its headline numbers."""
    print(f"\n== {title} ==")
    for k, v in headline.items():
        print(f"  {k:<28} {_fmt(v)}")
    for k, v in outputs.items():
        print(f"  {k:<28} {v}")


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return "n/a" if v != v else f"{v:.4g}"  # NaN: an undefined figure
    return str(v)
