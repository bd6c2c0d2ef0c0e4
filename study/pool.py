"""The episode pool: run a study's tasks here, in local worker processes, or on Ray.

``run_tasks(cfg, tasks, workers, backend, on_result)`` calls ``on_result(task, result)``
in this process as each episode finishes, in whatever order they finish (the store writes
each one down then; :mod:`vlink.study.store`). Every backend runs the same
:class:`~vlink.study.experiment.EpisodeRunner` (one pybullet client, one arm model and, with
the detector, one Kinect view and onnxruntime session per process), and an episode's result
depends only on (config, seed, scene, condition), so the backends' outputs are the same bytes.

- ``local`` (default), ``workers == 1``: in this process.
- ``local``, ``workers > 1``: a :func:`vlink.jobs.worker_pool` of that many processes.
- ``ray``: one Ray task per episode (:mod:`vlink.study.ray_pool`), on a local Ray instance
  of ``workers`` CPUs, the cluster at ``address``, or the one this process already joined.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, wait
from concurrent.futures.process import BrokenProcessPool

from vlink.errors import ConfigError
from vlink.jobs import worker_pool
from vlink.study.config import TeleopConfig
from vlink.study.episode import EpisodeResult
from vlink.study.experiment import EpisodeRunner
from vlink.study.scaling import BACKENDS, Backend
from vlink.study.store import Task

OnResult = Callable[[Task, EpisodeResult], None]

#: this process's runners, by (config JSON, perception): built on a worker's first episode
_RUNNERS: dict[tuple[str, str], EpisodeRunner] = {}


def runner_for(cfg_json: str, perception: str) -> EpisodeRunner:
    """This process's :class:`EpisodeRunner` of the config (built once, then reused)."""
    key = (cfg_json, perception)
    if key not in _RUNNERS:
        _RUNNERS[key] = EpisodeRunner(TeleopConfig.model_validate_json(cfg_json), perception)
    return _RUNNERS[key]


def run_task(cfg_json: str, perception: str, seed: int, task: Task) -> EpisodeResult:
    """One episode in this process (what every backend's worker runs)."""
    return runner_for(cfg_json, perception)(task.condition, seed, task.index, task.record_every)


def run_tasks(
    cfg: TeleopConfig,
    tasks: Sequence[Task],
    workers: int,
    on_result: OnResult,
    backend: Backend = "local",
    address: str | None = None,
) -> None:
    """Run ``tasks`` of ``cfg`` (its ``perception_kind``, its ``seed``), each result handed
    to ``on_result`` as it finishes (module docstring)."""
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; choose {' or '.join(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ConfigError("--address names a Ray cluster: give it with --backend ray")
    if not tasks:
        return
    if backend == "ray":
        from vlink.study.ray_pool import run_tasks_ray

        run_tasks_ray(cfg, tasks, workers, on_result, address)
    elif workers <= 1:
        _run_here(cfg, tasks, on_result)
    else:
        _run_local_pool(cfg, tasks, workers, on_result)


def _run_here(cfg: TeleopConfig, tasks: Sequence[Task], on_result: OnResult) -> None:
    runner = EpisodeRunner(cfg, cfg.perception_kind)
    try:
        for t in tasks:
            on_result(t, runner(t.condition, cfg.seed, t.index, t.record_every))
    finally:
        runner.close()


def _init_worker() -> None:
    pass


def _run_local_pool(
    cfg: TeleopConfig, tasks: Sequence[Task], workers: int, on_result: OnResult
) -> None:
    cfg_json, kind = cfg.model_dump_json(), cfg.perception_kind
    try:
        with worker_pool(min(workers, len(tasks)), _init_worker) as pool:
            # at most two episodes queued per worker: a result is handed on as soon as it
            # ends, and a stopped study has not sent its workers the whole list
            todo, running = list(reversed(tasks)), {}
            while todo or running:
                while todo and len(running) < 2 * workers:
                    t = todo.pop()
                    running[pool.submit(run_task, cfg_json, kind, cfg.seed, t)] = t
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for f in done:
                    on_result(running.pop(f), f.result())
    except BrokenProcessPool as e:
        raise ConfigError(
            "episode worker processes died (killed, out of memory, or started from a script "
            "without `if __name__ == '__main__':` round its work; workers=1 runs in this "
            "process); the finished episodes are kept: run it again to resume"
        ) from e
