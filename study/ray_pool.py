"""The Ray backend of the episode pool: one Ray task per episode.

    vlink run configs/sim/clutter.yaml --episodes 10000 --backend ray --out runs/c10k
    vlink run ... --backend ray --address ray://head:10001 --out runs/c10k   # a cluster

Each task runs :func:`vlink.study.pool.run_task` in a Ray worker process, which builds its
:class:`~vlink.study.experiment.EpisodeRunner` (its own pybullet client and, with the
detector, its own Kinect view and onnxruntime session) on its first episode and keeps it for
the next ones. A task whose worker dies (killed, out of memory, its node lost) is run again
by Ray, up to :data:`MAX_RETRIES` times; the episode is seeded by its scene index
(:func:`vlink.study.experiment.episode_rng`), so the retry gives the same result. Results
come back to this process, which writes each as it arrives (:mod:`vlink.study.store`).

Without ``address`` and outside a Ray session, a local instance of ``workers`` CPUs is
started and stopped again; a process already in a Ray session (``ray.init`` called by a
script or test) uses that one. The cluster's nodes need the same vlink (and its config's
model file) installed: Ray ships the task by reference to ``vlink.study.pool``.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING

from vlink.errors import ConfigError
from vlink.study.config import TeleopConfig
from vlink.study.scaling import check_ray_address, import_ray
from vlink.study.store import Task

if TYPE_CHECKING:
    from vlink.study.pool import OnResult

#: how often Ray runs a task again whose worker died (Ray's system failures)
MAX_RETRIES = 3
#: tasks in flight per CPU: enough to keep every worker busy, few enough that a stopped
#: study leaves little unfinished work behind
IN_FLIGHT_PER_CPU = 4


def run_tasks_ray(
    cfg: TeleopConfig,
    tasks: Sequence[Task],
    workers: int,
    on_result: OnResult,
    address: str | None = None,
) -> None:
    """Run ``tasks`` as Ray tasks, handing each result to ``on_result`` as it arrives."""
    ray = import_ray()
    from vlink.study.pool import run_task

    with ray_session(workers, address):
        remote = ray.remote(num_cpus=1, max_retries=MAX_RETRIES, retry_exceptions=False)
        task_fn = remote(run_task)
        cfg_ref = ray.put(cfg.model_dump_json())
        limit = max(2, IN_FLIGHT_PER_CPU * int(ray.cluster_resources().get("CPU", 1)))
        todo, running = list(reversed(tasks)), {}
        try:
            while todo or running:
                while todo and len(running) < limit:
                    t = todo.pop()
                    running[task_fn.remote(cfg_ref, cfg.perception_kind, cfg.seed, t)] = t
                done, _ = ray.wait(list(running), num_returns=1)
                for ref in done:
                    t = running.pop(ref)
                    try:
                        result = ray.get(ref)
                    except ray.exceptions.RayError as e:
                        raise ConfigError(
                            f"episode {t.name.removesuffix('.json')} failed on Ray after "
                            f"{MAX_RETRIES} retries ({type(e).__name__}); the finished "
                            "episodes are kept: run it again to resume"
                        ) from e
                    on_result(t, result)
        finally:
            for ref in running:
                ray.cancel(ref, force=True)


@contextlib.contextmanager
def ray_session(workers: int, address: str | None = None) -> Iterator[None]:
    """This process in a Ray session for the block: the one it is in already, else the
    cluster at ``address``, else a local instance of ``workers`` CPUs (stopped after)."""
    ray = import_ray()
    if ray.is_initialized():
        yield
        return
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no report home from a study
    if address and address != "auto":
        check_ray_address(address)
    kw: dict = {"address": address} if address else {"num_cpus": max(1, workers)}
    try:
        ray.init(**kw, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    except ConnectionError as e:
        raise ConfigError(f"no Ray cluster at --address {address!r}: {e}") from None
    try:
        yield
    finally:
        ray.shutdown()


def local_ray(num_cpus: int) -> None:
    """Join a local Ray instance of ``num_cpus`` CPUs, quietly (tests, benchmarks)."""
    ray = import_ray()
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False,
             logging_level="ERROR", object_store_memory=100 * 1024**2)  # fmt: skip
