"""The training loop: epochs of ``training/step.py``'s optimisation step (region loss,
optimiser with warm-up + cosine), EMA, ``time_limit``'s plan, validation mAP every
``val_every`` epochs, atomic ``best.pt`` / ``last.pt``, a CSV log and a PNG of the
curves, ``resume``, and DistributedDataParallel when started by torchrun.

Determinism: model init under ``torch.manual_seed(seed)`` (forked RNG), the sample order
from DistributedSampler's seed (also with one process, so N processes see the same global
batches as one where the image count divides over them; else the sampler repeats a few
images each epoch to even the shares, and the run says so), augmentation seeded per
(seed, epoch, sample), the multi-scale size per (seed, epoch, step).
"""

from __future__ import annotations

import contextlib
import math
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler
from tqdm import tqdm

from vlink.data.dataset import DatasetSplit
from vlink.data.scenes import trained_scenes
from vlink.detector.checkpoint import save_checkpoint
from vlink.detector.model import PostConfig, YoloV2, build_model
from vlink.detector.torch_detector import TorchDetector
from vlink.errors import ConfigError
from vlink.training.budget import (
    COCOEVAL_S,
    PLAN_STEPS,
    EpochPlan,
    StepClock,
    must_stop,
    plan_epochs,
    projected_seconds,
)
from vlink.training.config import TrainConfig
from vlink.training.curves import append_row, plot_curves
from vlink.training.data import (
    collate,
    to_network,
)
from vlink.training.distributed import (
    DistInfo,
    all_reduce_mean,
    barrier,
    broadcast_float,
    init_distributed,
)
from vlink.training.ema import ModelEMA
from vlink.training.evaluate import EvalResult, evaluate
from vlink.training.loss import RegionLoss
from vlink.training.resume import log_last_epoch, restore
from vlink.training.run_info import diverged, pending_decode_seconds, run_line, run_meta
from vlink.training.run_inputs import RunInputs, run_inputs
from vlink.training.step import (
    autocast_dtype,
    compile_net,
    first_step,
    lr_factor,
    make_optimizer,
    optimise_step,
    select_device,
)


@dataclass
class TrainResult:
    out: Path
    best: Path
    last: Path
    epochs_run: int
    best_map50_95: float
    last_eval: EvalResult | None
    anchors: list[list[float]]
    anchor_fit: float
    wall_s: float
    first_loss: float
    last_loss: float
    step_mode: str = "eager"  #: how the steps ran: "torch.compile", or "eager (why)"
    plan: EpochPlan | None = None  #: what ``time_limit`` decided (None: no limit, or resumed)
    stopped_early: bool = False  #: ended before the planned epochs to keep the time limit


def _val_detector(model: YoloV2, names: list[str], cfg: TrainConfig, device) -> TorchDetector:
    post = PostConfig(
        conf_threshold=cfg.eval_conf, nms_iou=cfg.post.nms_iou, max_det=cfg.post.max_det
    )
    return TorchDetector(model, names, cfg.model.input_size, post, device)


def validate(
    model: YoloV2, names: list[str], cfg: TrainConfig, split: DatasetSplit, device
) -> EvalResult:
    was_training = model.training
    try:
        det = _val_detector(model, names, cfg, device)
        return evaluate(
            det,
            split,
            cfg.post.conf_threshold,
            limit=cfg.limit_val,
            every_class=cfg.eval_every_class,
        )
    finally:
        model.train(was_training)


def validation_seconds(
    model: YoloV2, names: list[str], cfg: TrainConfig, split: DatasetSplit, device, probe: int = 8
) -> float:
    """Projected seconds of one validation, for ``time_limit``'s plan: the median seconds
    of an image (read and detected) over ``probe`` images after a first one that warms the
    kernels up, times the validated images, plus pycocotools' share."""
    n_val = cfg.val_images(len(split))  # >= 1: an empty validation split is refused
    was_training = model.training
    try:
        det = _val_detector(model, names, cfg, device)
        detect = det.detect_both if cfg.eval_every_class else det  # what validate() runs
        seconds = []
        for i in range(min(probe + 1, n_val)):
            t0 = time.perf_counter()
            detect(split.read_rgb(i))
            seconds.append(time.perf_counter() - t0)
        return statistics.median(seconds[1:] or seconds) * n_val + COCOEVAL_S
    finally:
        model.train(was_training)


def train(cfg: TrainConfig, resume: bool = False, progress: bool = True) -> TrainResult:
    """Train YOLOv2 on ``cfg.data``; write checkpoints and logs to ``cfg.out``, whose lock
    (:func:`vlink.io.hold_folder`) rank 0 holds until the run ends, however it ends."""
    with contextlib.ExitStack() as held:
        return _train(cfg, resume, progress, held)


@dataclass
class _Parts:
    """The model and what optimises it; ``total_iters[0]`` is the schedule's length."""

    model: YoloV2
    fmt: torch.memory_format
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LambdaLR
    total_iters: list[int]
    warmup_iters: int
    steps_per_epoch: int
    ema: ModelEMA | None
    amp_dtype: torch.dtype | None
    scaler: torch.amp.GradScaler


@dataclass
class _State:
    """What changes as the run goes: epochs planned and fixed, the best mAP, timings."""

    start_epoch: int = 0
    best: float = -1.0
    fixed_epochs: int | None = None  #: fixed by a time limit's plan (or its early stop)
    earlier_s: float = 0.0  #: training seconds of the processes this run resumes
    val_s: float = 0.0  #: seconds of the last validation (or their projection)
    planned: int = 0
    plan: EpochPlan | None = None
    step_mode: str = "eager"
    ev: EvalResult | None = None
    first_loss: float = float("nan")
    last_loss: float = float("nan")
    epochs_run: int = 0
    stopped_early: bool = False


def _parts(cfg: TrainConfig, run: RunInputs) -> _Parts:
    """The model (initialised under ``torch.manual_seed(cfg.seed)``), optimiser, schedule,
    EMA and gradient scaler."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        model = build_model(
            cfg.model, len(run.names), torch.tensor(run.anchors, dtype=torch.float32)
        )
    fmt = torch.channels_last if cfg.channels_last else torch.contiguous_format
    model.to(run.device, memory_format=fmt).train()
    optimizer = make_optimizer(model, cfg)
    steps_per_epoch = math.ceil(len(run.ds) / cfg.batch_size)
    total_iters = [steps_per_epoch * cfg.epochs]  # a time limit's plan may shorten it
    warmup_iters = max(1, round(cfg.optim.warmup_epochs * steps_per_epoch))
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer,
        lambda it: lr_factor(it, warmup_iters, total_iters[0], cfg.optim.final_lr_fraction),
    )
    ema = ModelEMA(model, cfg.ema_decay) if cfg.ema_decay > 0 else None
    amp_dtype = autocast_dtype(cfg, run.device)
    scaler = torch.amp.GradScaler("cuda", enabled=amp_dtype == torch.float16)
    return _Parts(
        model, fmt, optimizer, scheduler, total_iters, warmup_iters, steps_per_epoch, ema,
        amp_dtype, scaler,
    )  # fmt: skip


def _restore(cfg: TrainConfig, run: RunInputs, p: _Parts) -> _State:
    """The state to start from: a fresh one, or the resumed checkpoint's (its CSV row of
    the last epoch logged again where a stopped run left it out)."""
    st = _State()
    if run.ckpt is not None:
        r = restore(run.ckpt, p.model, p.optimizer, p.scheduler, p.ema, p.scaler)
        st.start_epoch, st.best, st.fixed_epochs = r.start_epoch, r.best, r.fixed_epochs
        st.earlier_s, st.val_s = r.earlier_s, r.val_s
        if run.dinfo.is_main and log_last_epoch(run.csv_path, run.ckpt):
            plot_curves(run.csv_path, run.png_path)
    st.planned = int(st.fixed_epochs) if st.fixed_epochs is not None else cfg.epochs
    p.total_iters[0] = p.steps_per_epoch * st.planned
    return st


def _loader(cfg: TrainConfig, run: RunInputs) -> tuple[DistributedSampler, DataLoader]:
    """The sampler (seeded, also with one process) and the loader of the training images."""
    ds, dinfo = run.ds, run.dinfo
    sampler = DistributedSampler(
        ds, num_replicas=dinfo.world_size, rank=dinfo.rank, shuffle=True, seed=cfg.seed
    )
    loader = DataLoader(
        ds, batch_size=run.local_bs, sampler=sampler, collate_fn=collate, num_workers=cfg.workers
    )
    if len(ds) % dinfo.world_size and dinfo.is_main:
        tqdm.write(
            f"note: {len(ds)} images do not divide over {dinfo.world_size} processes: "
            f"each epoch repeats {dinfo.world_size - len(ds) % dinfo.world_size} to even the "
            "shares, so its batches are not one process's"
        )
    return sampler, loader


def _train(
    cfg: TrainConfig, resume: bool, progress: bool, held: contextlib.ExitStack
) -> TrainResult:
    t_start = time.perf_counter()
    if cfg.data is None:
        raise ConfigError("no dataset given: use --data DIR (holding train/ and val/)")
    device_type = "cuda" if (cfg.device != "cpu" and torch.cuda.is_available()) else "cpu"
    dinfo = init_distributed(device_type)
    device = select_device(cfg, dinfo)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    run = run_inputs(cfg, resume, held, dinfo, device)
    p = _parts(cfg, run)
    st = _restore(cfg, run, p)
    eager_net = DistributedDataParallel(p.model) if dinfo.enabled else p.model
    net, st.step_mode = compile_net(eager_net, cfg, device)
    loss_fn = RegionLoss(cfg.loss, p.model.coder)
    sampler, loader = _loader(cfg, run)
    limit_s = cfg.time_limit * 60 if cfg.time_limit is not None else None
    if limit_s is not None and run.ckpt is not None and st.val_s <= 0:
        # resumed from a run that never validated: time one validation for the early stop
        st.val_s = (
            validation_seconds(p.model, run.names, cfg, run.val_split, device)
            if dinfo.is_main
            else 0
        )
        st.val_s = broadcast_float(st.val_s, dinfo)
    # the plan is made once, in the first epoch, at the latest one step after the warm-up's
    # last: the learning rates used so far do not depend on the run's length
    # (training/budget.py)
    plan_at = min(PLAN_STEPS + 1, p.warmup_iters + 1, p.steps_per_epoch) if run.ckpt is None else 0
    if progress and dinfo.is_main:
        line = run_line(
            cfg, run.ds, len(run.val_split), st.planned, st.fixed_epochs, device, dinfo,
            p.amp_dtype,
        )  # fmt: skip
        tqdm.write(line + f", {st.step_mode} -> {run.out}")
        if net is not eager_net:
            tqdm.write(
                "compiling the network's forward and backward at the first step "
                "(20-60 s on 2 cores, again for each new input shape)"
            )
    scenes = trained_scenes(run.train_splits, cfg.limit_train)
    meta = run_meta(cfg, run.fingerprint, scenes, run.names, run.anchors)  # checkpoints' first
    loop = _EpochLoop(cfg, run, p, st, loss_fn, eager_net, net, sampler, loader, limit_s,
                      plan_at, t_start, progress)  # fmt: skip
    for epoch in range(st.start_epoch, st.planned):
        sums, n_steps, clock = loop.train_epoch(epoch)
        st.epochs_run += 1
        st.last_loss = sums.get("loss", float("nan")) / max(n_steps, 1)
        row = {"epoch": epoch + 1, **{k2: v / max(n_steps, 1) for k2, v in sums.items()}}
        row["loss"] = st.last_loss
        is_last = epoch + 1 == st.planned
        if limit_s is not None and not is_last:
            is_last = _stops_early(cfg, run, p, st, epoch, clock, limit_s, t_start, progress)
        if dinfo.is_main:
            _end_epoch(cfg, run, p, st, epoch, row, is_last, meta, t_start, progress)
        barrier(dinfo)
        if is_last:
            break
    return TrainResult(
        run.out,
        run.best_path,
        run.last_path,
        st.epochs_run,
        st.best if st.best >= 0 else float("nan"),  # -1: no validation gave a figure (no balls)
        st.ev,
        [[float(a), float(b)] for a, b in np.asarray(run.anchors)],
        run.anchor_fit,
        time.perf_counter() - t_start,
        st.first_loss,
        st.last_loss,
        st.step_mode,
        st.plan,
        st.stopped_early,
    )


@dataclass
class _EpochLoop:
    """One epoch's optimisation steps; makes ``time_limit``'s plan at step ``plan_at``."""

    cfg: TrainConfig
    run: RunInputs
    p: _Parts
    st: _State
    loss_fn: RegionLoss
    eager_net: torch.nn.Module
    net: torch.nn.Module
    sampler: DistributedSampler
    loader: DataLoader
    limit_s: float | None
    plan_at: int
    t_start: float
    progress: bool

    def train_epoch(self, epoch: int) -> tuple[dict[str, float], int, StepClock]:
        """Run ``epoch``: the summed per-step means (loss and its parts), steps, the clock."""
        cfg, run, p, st, dinfo = self.cfg, self.run, self.p, self.st, self.run.dinfo
        ds = run.ds
        self.sampler.set_epoch(epoch)
        ds.set_epoch(epoch)
        clock = StepClock(time.perf_counter(), ds.decode_seconds)
        bar = tqdm(
            self.loader,
            desc=f"epoch {epoch + 1}/{st.planned}",
            disable=not (self.progress and dinfo.is_main),
            leave=False,
        )
        sums: dict[str, float] = {}
        n_steps = 0
        for step, (images, targets) in enumerate(bar):
            size = cfg.model.input_size
            if cfg.multiscale:
                r = np.random.default_rng([cfg.seed, epoch, step])
                k = int(r.integers(-cfg.multiscale, cfg.multiscale + 1))
                size = (size[0] + 32 * k, size[1] + 32 * k)
            x, ts = to_network(images, targets, size)
            x = x.to(run.device, memory_format=p.fmt, non_blocking=True)
            seen = (epoch * p.steps_per_epoch + step) * cfg.batch_size
            step_args = (
                self.loss_fn, p.optimizer, p.scaler, p.amp_dtype, cfg.optim.grad_clip, x, ts, seen
            )  # fmt: skip
            lv, parts = self._step(step_args, epoch, n_steps)
            for k2, v in {"loss": lv, **parts}.items():
                sums[k2] = sums.get(k2, 0.0) + v
            n_steps += 1
            bar.set_postfix(loss=f"{lv:.3f}", lr=f"{p.scheduler.get_last_lr()[0]:.2e}")
            clock.tick(time.perf_counter(), ds.decode_seconds)
            if self.limit_s is not None and epoch * p.steps_per_epoch + n_steps == self.plan_at:
                self._make_plan(clock, epoch * p.steps_per_epoch + n_steps)
                bar.set_description(f"epoch {epoch + 1}/{st.planned}")
                if self.progress and dinfo.is_main:
                    tqdm.write(st.plan.message())
        return sums, n_steps, clock

    def _step(self, step_args: tuple, epoch: int, n_steps: int) -> tuple[float, dict]:
        """One optimisation step (the first through torch.compile, falling back to eager),
        the schedule's step and the EMA's; the loss and its parts averaged over ranks."""
        p, st, dinfo = self.p, self.st, self.run.dinfo
        if self.net is not self.eager_net and n_steps == 0 and epoch == st.start_epoch:
            self.net, loss, parts, why = first_step(
                self.net, self.eager_net, dinfo.enabled, step_args, optimise_step
            )
            if why is not None:
                st.step_mode = f"eager (torch.compile failed: {why})"
                if dinfo.is_main:
                    tqdm.write(f"torch.compile failed ({why}); training eagerly")
        else:
            loss, parts = optimise_step(self.net, *step_args)
        p.scheduler.step()
        if p.ema is not None:
            p.ema.update(p.model)
        means = all_reduce_mean({"loss": float(loss.detach()), **parts}, dinfo)
        lv = means.pop("loss")
        if not math.isfinite(lv):  # the same on every rank: the mean over them
            raise diverged(lv, epoch, n_steps, p.scheduler.get_last_lr()[0], self.run.last_path)
        if math.isnan(st.first_loss):
            st.first_loss = lv
        return lv, means

    def _make_plan(self, clock: StepClock, steps_done: int) -> None:
        """``time_limit``'s plan; the schedule is stretched or shortened to its length."""
        cfg, run, p, st = self.cfg, self.run, self.p, self.st
        st.plan = _plan(
            cfg, self.limit_s, clock, run.val_split, run.names, p.model, run.device, run.dinfo,
            self.t_start - st.earlier_s, steps_done, p.steps_per_epoch,
            pending_decode_seconds(run.ds, len(self.sampler)),
        )  # fmt: skip
        st.planned = st.plan.epochs
        if st.planned < cfg.epochs:  # a resumed run keeps the shortened schedule
            st.fixed_epochs = st.planned
        st.val_s = st.plan.val_s
        p.total_iters[0] = p.steps_per_epoch * st.planned
        # the next step's learning rate, from the planned length (as its replay)
        p.scheduler.last_epoch -= 1
        p.scheduler.step()


def _stops_early(
    cfg: TrainConfig,
    run: RunInputs,
    p: _Parts,
    st: _State,
    epoch: int,
    clock: StepClock,
    limit_s: float,
    t_start: float,
    progress: bool,
) -> bool:
    """Whether another epoch would end past the time limit (decided on every rank alike)."""
    now_s = time.perf_counter() - t_start + st.earlier_s
    validates_now = (epoch + 1) % cfg.val_every == 0
    epoch_s = p.steps_per_epoch * clock.step_s()
    stop = float(must_stop(now_s, validates_now, epoch_s, st.val_s, limit_s))
    if not broadcast_float(stop, run.dinfo):
        return False
    st.stopped_early = True
    st.fixed_epochs = epoch + 1
    if progress and run.dinfo.is_main:
        tqdm.write(
            f"time_limit {cfg.time_limit:g} min: another epoch would end past it; "
            f"stopping after epoch {epoch + 1} of {st.planned} (learning rate "
            "not fully decayed)"
        )
    return True


def _end_epoch(
    cfg: TrainConfig,
    run: RunInputs,
    p: _Parts,
    st: _State,
    epoch: int,
    row: dict[str, float],
    is_last: bool,
    meta: dict,
    t_start: float,
    progress: bool,
) -> None:
    """Rank 0's end of an epoch: validate when due, write best.pt and last.pt, the CSV row
    and the curves, and print the epoch's line."""
    deploy = p.ema.ema if p.ema is not None else p.model
    row.update(dict.fromkeys(("map50", "map50_95", "P", "R"), float("nan")))
    validated = (epoch + 1) % cfg.val_every == 0 or is_last
    if validated:
        t_val = time.perf_counter()
        st.ev = ev = validate(deploy, run.names, cfg, run.val_split, run.device)
        st.val_s = time.perf_counter() - t_val
        row.update(map50=ev.map50, map50_95=ev.map50_95, P=ev.precision, R=ev.recall)
    row["lr"] = p.scheduler.get_last_lr()[0]
    row["seconds"] = time.perf_counter() - t_start + st.earlier_s  # across resumes
    fitness = row["map50_95"]
    state = {
        **meta,
        "model": deploy.state_dict(),
        "raw_model": p.model.state_dict(),
        "optimizer": p.optimizer.state_dict(),
        "scheduler": p.scheduler.state_dict(),
        "ema": p.ema.state_dict() if p.ema is not None else None,
        "scaler": p.scaler.state_dict(),
        "epoch": epoch,
        "planned_epochs": st.fixed_epochs,
        "train_seconds": row["seconds"],
        "val_seconds": st.val_s,
        "best_map": max(st.best, fitness if not math.isnan(fitness) else -1.0),
        "metrics": {k2: float(v) for k2, v in row.items()},
    }
    # best.pt before last.pt: last.pt's best_map then never names a model that is not on
    # disk (a run stopped between the two redoes this epoch on --resume)
    if (not math.isnan(fitness) and fitness > st.best) or not run.best_path.exists():
        st.best = max(st.best, fitness if not math.isnan(fitness) else -1.0)
        save_checkpoint(run.best_path, state)
    save_checkpoint(run.last_path, state)
    append_row(run.csv_path, row)
    plot_curves(run.csv_path, run.png_path)
    if progress:
        val = (
            f"val mAP50 {row['map50']:.3f}  mAP50-95 {row['map50_95']:.3f}"
            if validated
            else f"(validation every {cfg.val_every} epochs)"
        )
        tqdm.write(f"epoch {epoch + 1}/{st.planned}: loss {st.last_loss:.3f}  {val}")


def _plan(
    cfg: TrainConfig,
    limit_s: float,
    clock: StepClock,
    val_split: DatasetSplit,
    names: list[str],
    model: YoloV2,
    device: torch.device,
    dinfo: DistInfo,
    t_run0: float,
    steps_done: int,
    steps_per_epoch: int,
    once_s: float,
) -> EpochPlan:
    """``time_limit``'s plan (training/budget.py), made on rank 0 and shared with the others.

    ``t_run0``: ``time.perf_counter()`` at the run's start, earlier processes included;
    ``once_s``: one-off seconds still to come (the first epoch's remaining decoding).
    """
    step_s, val_s, epochs, projected = clock.step_s(), 0.0, cfg.epochs, 0.0
    if dinfo.is_main:
        val_s = validation_seconds(model, names, cfg, val_split, device)
        now_s = time.perf_counter() - t_run0
        args = (now_s, steps_done, steps_per_epoch, step_s, val_s, cfg.val_every, once_s)
        epochs = plan_epochs(limit_s, cfg.epochs, lambda e: projected_seconds(e, *args))
        projected = projected_seconds(epochs, *args)
    shared = [broadcast_float(v, dinfo) for v in (epochs, step_s, val_s, projected)]
    return EpochPlan(int(shared[0]), cfg.epochs, limit_s, *shared[1:])
