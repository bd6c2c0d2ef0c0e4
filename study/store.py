"""A study's episodes on disk: one file per finished episode, and the manifest that pins them.

A study folder (``vlink run``, ``vlink experiment``, each half of ``vlink demo``) holds::

    study.json                 the manifest: config hash, seed, conditions, shard, code version
    episodes/000017.direct.with.json      one finished episode (EpisodeResult.to_dict, with
                                          its trajectory), written atomically when it ends
    episodes/extra.000000.careful.without.json   Fig. 9a's other condition on scene 0 (plots)

Episode ``k`` of condition ``c`` depends only on (config, seed, k, c)
(:func:`vlink.study.experiment.episode_rng`), so a study is cut by scene index as ``vlink
synth`` cuts frames: shard ``i/n`` runs the scenes with ``k % n == i``
(:func:`vlink.data.synth_job.parse_shard` reads ``i/n``). A folder whose manifest matches
the config resumes: the episodes found are kept, the others run. A manifest of another
config, shard or vlink version is refused in one line. The summary is always assembled from
the episode files (JSON's floats round-trip exactly), so an interrupted, resumed, sharded
or Ray-run study writes the same bytes as one run straight through.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import vlink
from vlink.errors import ConfigError
from vlink.io import remove_stale_tmp, write_json
from vlink.study.config import TeleopConfig
from vlink.study.episode import EpisodeResult
from vlink.study.experiment import Condition

MANIFEST = "study.json"
EPISODES = "episodes"
#: the config keys that decide no episode's bytes (how many processes ran them)
UNHASHED = ("workers",)


@dataclass(frozen=True)
class Task:
    """One episode to run: the condition on scene ``index``; ``extra`` for Fig. 9a's other
    condition on scene 0 (plotted, not counted); ``record_every`` > 0 keeps its trajectory."""

    condition: Condition
    index: int
    record_every: int = 0
    extra: bool = False

    @property
    def name(self) -> str:
        c = self.condition
        stem = f"{self.index:06d}.{c.operator}.{'with' if c.avoidance else 'without'}.json"
        return f"extra.{stem}" if self.extra else stem


def config_hash(cfg: TeleopConfig) -> str:
    """sha256 of the resolved config (canonical JSON) without :data:`UNHASHED`'s keys."""
    data = cfg.model_dump(mode="json")
    for k in UNHASHED:
        data.pop(k, None)
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(text.encode()).hexdigest()


def git_commit() -> str | None:
    """The commit of the vlink checkout running (None outside a git checkout)."""
    root = Path(vlink.__file__).resolve().parents[1]
    try:
        res = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=10, check=False)  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip() or None if res.returncode == 0 else None


def model_hash(cfg: TeleopConfig) -> str | None:
    """sha256 of the ONNX model the detector perception loads (None for the oracle)."""
    if cfg.perception_kind != "detector":
        return None
    from vlink.runtime.perception import resolve_model, runtime_config

    rc = runtime_config(cfg.perception)
    if rc.detector_kind != "onnx":
        return rc.detector_kind
    return hashlib.sha256(Path(resolve_model(rc.model)).read_bytes()).hexdigest()


def shard_scenes(episodes: int, shard: tuple[int, int]) -> range:
    """The scene indices of shard ``(i, n)``: ``k % n == i`` for k < episodes."""
    return range(shard[0], episodes, shard[1])


def plan_tasks(
    cfg: TeleopConfig,
    conditions: Sequence[Condition],
    shard: tuple[int, int] = (0, 1),
    record_first: int = 3,
    record_every: int = 10,
) -> list[Task]:
    """The shard's episodes, ordered by (scene, condition); where the plots are on, the shard
    holding scene 0 and only one avoidance setting runs the other on scene 0 too (Fig. 9a)."""
    scenes = shard_scenes(cfg.episodes, shard)
    tasks = [
        Task(c, k, record_every if k < record_first else 0) for k in scenes for c in conditions
    ]
    if cfg.plot and 0 in scenes and {c.avoidance for c in conditions} != {True, False}:
        c0 = conditions[0]
        tasks.append(Task(Condition(c0.operator, not c0.avoidance), 0, record_every, extra=True))
    return tasks


def manifest(
    cfg: TeleopConfig, conditions: Sequence[Condition], shard: tuple[int, int], title: str
) -> dict:
    """What pins a study folder: the config (hash and seed), conditions, shard, code, model."""
    return {
        "title": title,
        "config_sha256": config_hash(cfg),
        "seed": cfg.seed,
        "episodes": cfg.episodes,
        "perception": cfg.perception_kind,
        "conditions": [[c.operator, c.avoidance] for c in conditions],
        "shard": list(shard),
        "vlink_version": vlink.__version__,
        "commits": [git_commit()],
        "model_sha256": model_hash(cfg),
    }


def read_manifest(folder: Path) -> dict | None:
    """``folder``'s manifest (None where there is none)."""
    path = folder / MANIFEST
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ConfigError(f"{str(path)!r} is not a study manifest ({e})") from None
    if not isinstance(data, dict) or "config_sha256" not in data:
        raise ConfigError(f"{str(path)!r} is not a study manifest (no config_sha256)")
    return data


def mismatch(old: dict, new: dict) -> str | None:
    """What differs between two manifests' studies (None: the same study and shard), named
    for the one-line refusal; a different commit is not a mismatch (see :func:`open_study`)."""
    for key, what in (("vlink_version", "vlink version"), ("seed", "seed"),
                      ("config_sha256", "config"), ("conditions", "conditions"),
                      ("model_sha256", "detector model"), ("shard", "shard")):  # fmt: skip
        if old.get(key) != new.get(key):
            a, b = old.get(key), new.get(key)
            if key in ("config_sha256", "model_sha256"):
                a, b = str(a)[:12], str(b)[:12]
            return f"{what} {a} there, {b} here"
    return None


def same_config(folder: Path, new: dict) -> bool:
    """Whether ``folder/config.yaml``, read by this vlink, is the config ``new`` pins: a
    resumed study whose hash changed only by a key that a later vlink added (with its
    default) is the same study."""
    import yaml
    from pydantic import ValidationError

    try:
        data = yaml.safe_load((folder / "config.yaml").read_text(encoding="utf-8"))
        return config_hash(TeleopConfig.model_validate(data)) == new["config_sha256"]
    except (OSError, UnicodeDecodeError, yaml.YAMLError, ValidationError, TypeError):
        return False


def open_study(folder: Path, new: dict) -> tuple[dict, set[str]]:
    """Pin ``folder`` to the study ``new`` describes and return (its manifest, the names of
    the episode files already there). A folder of another study is a ConfigError; one
    resumed by another commit of vlink keeps both commits in ``commits`` (a merge refuses
    shards whose commits differ)."""
    old = read_manifest(folder)
    eps = folder / EPISODES
    if old is None and eps.is_dir() and any(eps.glob("*.json")):
        raise ConfigError(f"{str(folder)!r} holds episodes but no {MANIFEST}: give another --out")
    if old is not None:
        if old["config_sha256"] != new["config_sha256"] and same_config(folder, new):
            old = {**old, "config_sha256": new["config_sha256"]}  # a key this vlink added
        if why := mismatch(old, new):
            raise ConfigError(
                f"{str(folder)!r} holds episodes of another study ({why}): give another --out, "
                "or remove the folder to start again"
            )
        commits = list(dict.fromkeys([*old.get("commits", []), *new["commits"]]))
        new = {**new, "commits": commits}
    eps.mkdir(parents=True, exist_ok=True)
    remove_stale_tmp(eps)  # a killed study's half-written episode (the caller holds the folder)
    write_json(folder / MANIFEST, new)
    return new, {p.name for p in eps.glob("*.json")}


def write_episode(folder: Path, task: Task, result: EpisodeResult) -> None:
    """One finished episode, atomically (a killed study leaves it whole or absent)."""
    write_json(folder / EPISODES / task.name, result.to_dict(with_trajectory=True), indent=None)


def read_episode(folder: Path, task: Task) -> EpisodeResult:
    """The episode file of ``task`` as an :class:`EpisodeResult`."""
    path = folder / EPISODES / task.name
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        return EpisodeResult(**data)
    except FileNotFoundError:
        raise ConfigError(f"{str(path)!r} is missing: run the study again to finish it") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, TypeError) as e:
        raise ConfigError(f"{str(path)!r} is not an episode of this vlink ({e})") from None


def read_episodes(folder: Path, tasks: Iterable[Task]) -> list[EpisodeResult]:
    """The episodes of ``tasks`` from ``folder``, in the order given."""
    return [read_episode(folder, t) for t in tasks]
