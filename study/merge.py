"""Merge shard folders of one study into the study's outputs, as if it had run in one piece.

Each folder is one shard's :func:`vlink.study.study.run_study` output (``study.json``,
``config.yaml``, ``episodes/``; :mod:`vlink.study.store`), or one shard of ``vlink demo``
(``detector/`` and ``oracle/``, each such a folder). The merge refuses, in one line each:
folders of different configs, seeds, conditions, detector models, vlink versions or commits;
two shards covering a scene twice; scenes no shard covers; a shard with episodes missing.
Then it writes ``out/summary.json``, ``report.md``, ``config.yaml`` and the plots from the
episodes in (scene, condition) order, the bytes the unsharded study writes, and links the
episode files into ``out/episodes/`` with a manifest of shard 0/1, so ``out`` is that
study's folder (a run into it again finds every episode done).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import yaml

from vlink.errors import ConfigError
from vlink.io import ensure_writable_dir, hold_folder, write_json
from vlink.jobs import check_job_output
from vlink.study.config import TeleopConfig
from vlink.study.experiment import Condition
from vlink.study.store import (
    EPISODES,
    MANIFEST,
    Task,
    config_hash,
    plan_tasks,
    read_episodes,
    read_manifest,
    shard_scenes,
)
from vlink.study.study import StudyResult, write_study

#: manifest keys two shards of one study share, and how a refusal names them
SAME = (("vlink_version", "vlink version"), ("commits", "commits"), ("seed", "seed"),
        ("config_sha256", "config"), ("conditions", "conditions"),
        ("model_sha256", "detector model"), ("title", "job"))  # fmt: skip


def _show(key: str, value: object) -> str:
    if key in ("config_sha256", "model_sha256") and value is not None:
        return str(value)[:12]
    if key == "commits" and isinstance(value, list):
        return "+".join(str(c)[:10] for c in value)
    return str(value)


def check_shards(folders: list[Path]) -> list[dict]:
    """The folders' manifests, after the checks of the module docstring (ConfigError)."""
    if not folders:
        raise ConfigError("give the shard folders to merge")
    mans = []
    for f in folders:
        m = read_manifest(f)
        if m is None:
            raise ConfigError(f"{str(f)!r} is not a study folder (no {MANIFEST})")
        mans.append(m)
    ref, f0 = mans[0], folders[0]
    for f, m in zip(folders[1:], mans[1:], strict=True):
        for key, what in SAME:
            if m.get(key) != ref.get(key):
                raise ConfigError(
                    f"{str(f)!r} and {str(f0)!r} are not shards of one study: {what} "
                    f"{_show(key, m.get(key))} against {_show(key, ref.get(key))}"
                )
    owner: dict[int, int] = {}
    for j, m in enumerate(mans):
        i, n = m["shard"]
        for k in shard_scenes(ref["episodes"], (i, n)):
            if k in owner:
                o = mans[owner[k]]["shard"]
                raise ConfigError(
                    f"{str(folders[j])!r} (shard {i}/{n}) and {str(folders[owner[k]])!r} (shard "
                    f"{o[0]}/{o[1]}) both hold scene {k}: give each shard once"
                )
            owner[k] = j
    missing = [k for k in range(ref["episodes"]) if k not in owner]
    if missing:
        ns = sorted({m["shard"][1] for m in mans})
        which = ", ".join(f"{k % n}/{n}" for n in ns for k in missing[:1])
        raise ConfigError(
            f"{len(missing)} of {ref['episodes']} scenes are in none of the folders (first: "
            f"scene {missing[0]}, of shard {which}): give every shard's folder"
        )
    return mans


def load_study_config(folder: Path, m: dict) -> TeleopConfig:
    """The shard's saved config, checked against its manifest's hash."""
    path = folder / "config.yaml"
    try:
        cfg = TeleopConfig.model_validate(yaml.safe_load(path.read_text(encoding="utf-8")))
    except (OSError, yaml.YAMLError, ValueError) as e:
        raise ConfigError(f"{str(path)!r} is not a study config ({type(e).__name__})") from None
    if config_hash(cfg) != m["config_sha256"]:
        raise ConfigError(f"{str(path)!r} is not the config its {MANIFEST} was made with")
    return cfg


def merge_studies(
    out: str | os.PathLike[str], folders: list[str | os.PathLike[str]]
) -> StudyResult:
    """Merge the shard folders of one study into ``out`` (module docstring)."""
    dirs = [Path(f) for f in folders]
    mans = check_shards(dirs)
    cfg = load_study_config(dirs[0], mans[0])
    conditions = [Condition(o, bool(a)) for o, a in mans[0]["conditions"]]
    episodes, files = [], []
    for f, m in zip(dirs, mans, strict=True):
        tasks = plan_tasks(cfg, conditions, tuple(m["shard"]))
        missing = [t for t in tasks if not (f / EPISODES / t.name).is_file()]
        if missing:
            i, n = m["shard"]
            raise ConfigError(
                f"{str(f)!r} (shard {i}/{n}) is unfinished: {len(missing)} of its {len(tasks)} "
                f"episodes are missing (first: {missing[0].name}); run it again to finish it"
            )
        episodes += list(zip(tasks, read_episodes(f, tasks), strict=True))
        files += [(f / EPISODES / t.name, t.name) for t in tasks]
    order = {c: j for j, c in enumerate(conditions)}

    def key(pair: tuple[Task, object]) -> tuple[int, int]:
        return pair[0].index, order[pair[0].condition]

    extra = [e for t, e in episodes if t.extra]
    ordered = [e for _, e in sorted((p for p in episodes if not p[0].extra), key=key)]
    out_dir = Path(out)
    if any(out_dir.resolve() == d.resolve() for d in dirs):
        raise ConfigError(f"--out {str(out)!r} is one of the shards: give a new folder")
    check_job_output(out_dir, TeleopConfig)
    out_dir = ensure_writable_dir(out_dir)
    with hold_folder(out_dir, "vlink run, experiment or merge"):
        old = read_manifest(out_dir)
        whole = {**mans[0], "shard": [0, 1]}
        if old is not None and {**old, "commits": whole["commits"]} != whole:
            raise ConfigError(f"{str(out)!r} holds another study ({MANIFEST}): give a new folder")
        (out_dir / EPISODES).mkdir(exist_ok=True)
        for src, name in files:
            _link(src, out_dir / EPISODES / name)
        write_json(out_dir / MANIFEST, whole)
        cfg.save(out_dir / "config.yaml")
        return write_study(cfg, conditions, ordered, extra, out_dir, mans[0]["title"])


def _link(src: Path, dst: Path) -> None:
    """``dst`` as a hard link to ``src`` (a copy across file systems)."""
    if dst.exists():
        dst.unlink()
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)
