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
from vlink.data.scenes import SceneRecord, trained_scenes
from vlink.detector.checkpoint import save_checkpoint
from vlink.detector.model import PostConfig, YoloV2, build_model
from vlink.detector.torch_detector import TorchDetector
from vlink.errors import ConfigError, DataError, TrainingError
from vlink.io import check_not_over_inputs, ensure_writable_dir, hold_folder
from vlink.jobs import check_job_output
from vlink.training.anchors import kmeans_anchors, mean_best_iou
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
    BallDataset,
    check_images_read,
    collate,
    to_network,
    training_splits,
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
from vlink.training.resume import checkpoint_to_resume, data_fingerprint, log_last_epoch, restore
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


def hold_out(out: Path, held: contextlib.ExitStack, dinfo: DistInfo, take: bool) -> None:
    """Where ``take`` (rank 0 only), take ``out``'s lock into ``held``
    (:func:`vlink.io.hold_folder`); every rank then raises rank 0's refusal alike (under
    torchrun the others would otherwise go on into the first collective and fail there)."""
    refused = ""
    if take:
        try:
            held.enter_context(hold_folder(out, "vlink train"))
        except DataError as e:
            refused = str(e)
    if broadcast_float(1.0 if refused else 0.0, dinfo):
        raise DataError(refused or f"{str(out)!r} is in use by another vlink train (rank 0)")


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
    if cfg.batch_size % dinfo.world_size:
        raise ConfigError(
            f"batch_size={cfg.batch_size} must divide over {dinfo.world_size} processes"
        )
    local_bs = cfg.batch_size // dinfo.world_size
    train_splits, val_split, names = training_splits(Path(cfg.data), cfg.extra_train)
    ds = BallDataset(train_splits, cfg.augment, cfg.seed, cfg.cache_images, cfg.limit_train)
    if len(ds) == 0:
        raise DataError(f"training split {str(train_splits[0].root)!r} has no images")
    out = Path(cfg.out)
    last_path, best_path = out / "last.pt", out / "best.pt"
    csv_path, png_path = out / "results.csv", out / "curves.png"
    # on every rank (they only read), so that all of them stop alike
    splits = [("training split", s.root) for s in train_splits]
    check_not_over_inputs(out, [*splits, ("validation split", val_split.root)], folder=True)
    check_job_output(out, TrainConfig)
    # the folder's lock first where it exists (a running job's folder is refused as in use,
    # before its files are judged); the checks that may refuse the run before the folder is
    # made (a refused run leaves none behind); then the folder and its lock
    locked = dinfo.is_main and out.is_dir()
    hold_out(out, held, dinfo, take=locked)
    fingerprint = data_fingerprint(train_splits, val_split)
    ckpt = checkpoint_to_resume(cfg, last_path, resume, fingerprint, train_splits, val_split)
    wh = ds.box_sizes(cfg.model.input_size) if ckpt is None else None
    if wh is not None and len(wh) == 0:
        raise DataError("the training split has no (non-crowd) boxes to learn from")
    check_images_read(val_split, cfg.val_images(len(val_split)), "validation split")
    if dinfo.is_main and not locked:
        ensure_writable_dir(out)
    hold_out(out, held, dinfo, take=dinfo.is_main and not locked)
    if ckpt is not None:
        anchors = np.asarray(ckpt["anchors"].tolist())
    else:
        anchors = kmeans_anchors(wh, cfg.model.num_anchors, np.random.default_rng(cfg.anchor_seed))
    anchor_fit = mean_best_iou(wh, anchors) if not resume else 0.0  # not resume: wh is set

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        model = build_model(cfg.model, len(names), torch.tensor(anchors, dtype=torch.float32))
    fmt = torch.channels_last if cfg.channels_last else torch.contiguous_format
    model.to(device, memory_format=fmt).train()
    optimizer = make_optimizer(model, cfg)
    steps_per_epoch = math.ceil(len(ds) / cfg.batch_size)
    total_iters = [steps_per_epoch * cfg.epochs]  # a time limit's plan may shorten it
    warmup_iters = max(1, round(cfg.optim.warmup_epochs * steps_per_epoch))
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer,
        lambda it: lr_factor(it, warmup_iters, total_iters[0], cfg.optim.final_lr_fraction),
    )
    ema = ModelEMA(model, cfg.ema_decay) if cfg.ema_decay > 0 else None
    amp_dtype = autocast_dtype(cfg, device)
    scaler = torch.amp.GradScaler("cuda", enabled=amp_dtype == torch.float16)
    start_epoch, best = 0, -1.0
    # epochs fixed by a time limit's plan (or its early stop); kept by --resume
    fixed_epochs: int | None = None
    earlier_s, val_s = 0.0, 0.0
    if ckpt is not None:
        r = restore(ckpt, model, optimizer, scheduler, ema, scaler)
        start_epoch, best, fixed_epochs = r.start_epoch, r.best, r.fixed_epochs
        earlier_s, val_s = r.earlier_s, r.val_s
        if dinfo.is_main and log_last_epoch(csv_path, ckpt):
            plot_curves(csv_path, png_path)
    planned = int(fixed_epochs) if fixed_epochs is not None else cfg.epochs
    total_iters[0] = steps_per_epoch * planned
    eager_net = DistributedDataParallel(model) if dinfo.enabled else model
    net, step_mode = compile_net(eager_net, cfg, device)
    loss_fn = RegionLoss(cfg.loss, model.coder)
    sampler = DistributedSampler(
        ds, num_replicas=dinfo.world_size, rank=dinfo.rank, shuffle=True, seed=cfg.seed
    )
    loader = DataLoader(
        ds, batch_size=local_bs, sampler=sampler, collate_fn=collate, num_workers=cfg.workers
    )
    if len(ds) % dinfo.world_size and dinfo.is_main:
        tqdm.write(
            f"note: {len(ds)} images do not divide over {dinfo.world_size} processes: "
            f"each epoch repeats {dinfo.world_size - len(ds) % dinfo.world_size} to even the "
            "shares, so its batches are not one process's"
        )
    limit_s = cfg.time_limit * 60 if cfg.time_limit is not None else None
    if limit_s is not None and ckpt is not None and val_s <= 0:
        # resumed from a run that never validated: time one validation for the early stop
        val_s = validation_seconds(model, names, cfg, val_split, device) if dinfo.is_main else 0
        val_s = broadcast_float(val_s, dinfo)
    # the plan is made once, in the first epoch, at the latest one step after the warm-up's
    # last: the learning rates used so far do not depend on the run's length
    # (training/budget.py)
    plan_at = min(PLAN_STEPS + 1, warmup_iters + 1, steps_per_epoch) if ckpt is None else 0
    plan: EpochPlan | None = None
    if progress and dinfo.is_main:
        tqdm.write(
            _run_line(cfg, ds, len(val_split), planned, fixed_epochs, device, dinfo, amp_dtype)
            + f", {step_mode} -> {out}"
        )
        if net is not eager_net:
            tqdm.write(
                "compiling the network's forward and backward at the first step "
                "(20-60 s on 2 cores, again for each new input shape)"
            )
    scenes = trained_scenes(train_splits, cfg.limit_train)
    run_meta = _run_meta(cfg, fingerprint, scenes, names, anchors)  # every checkpoint's first keys
    ev: EvalResult | None = None
    first_loss = last_loss = float("nan")
    epochs_run, stopped_early = 0, False
    for epoch in range(start_epoch, planned):
        sampler.set_epoch(epoch)
        ds.set_epoch(epoch)
        clock = StepClock(time.perf_counter(), ds.decode_seconds)
        bar = tqdm(
            loader,
            desc=f"epoch {epoch + 1}/{planned}",
            disable=not (progress and dinfo.is_main),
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
            x = x.to(device, memory_format=fmt, non_blocking=True)
            seen = (epoch * steps_per_epoch + step) * cfg.batch_size
            step_args = (loss_fn, optimizer, scaler, amp_dtype, cfg.optim.grad_clip, x, ts, seen)
            if net is not eager_net and n_steps == 0 and epoch == start_epoch:
                net, loss, parts, why = first_step(
                    net, eager_net, dinfo.enabled, step_args, optimise_step
                )
                if why is not None:
                    step_mode = f"eager (torch.compile failed: {why})"
                    if dinfo.is_main:
                        tqdm.write(f"torch.compile failed ({why}); training eagerly")
            else:
                loss, parts = optimise_step(net, *step_args)
            scheduler.step()
            if ema is not None:
                ema.update(model)
            means = all_reduce_mean({"loss": float(loss.detach()), **parts}, dinfo)
            lv = means["loss"]
            if not math.isfinite(lv):  # the same on every rank: the mean over them
                raise _diverged(lv, epoch, step, scheduler.get_last_lr()[0], last_path)
            if math.isnan(first_loss):
                first_loss = lv
            for k2, v in means.items():
                sums[k2] = sums.get(k2, 0.0) + v
            n_steps += 1
            bar.set_postfix(loss=f"{lv:.3f}", lr=f"{scheduler.get_last_lr()[0]:.2e}")
            clock.tick(time.perf_counter(), ds.decode_seconds)
            if limit_s is not None and epoch * steps_per_epoch + n_steps == plan_at:
                plan = _plan(
                    cfg,
                    limit_s,
                    clock,
                    val_split,
                    names,
                    model,
                    device,
                    dinfo,
                    t_start - earlier_s,
                    epoch * steps_per_epoch + n_steps,
                    steps_per_epoch,
                    _pending_decode_seconds(ds, len(sampler)),
                )
                planned = plan.epochs
                if planned < cfg.epochs:  # a resumed run keeps the shortened schedule
                    fixed_epochs = planned
                val_s = plan.val_s
                total_iters[0] = steps_per_epoch * planned
                # the next step's learning rate, from the planned length (as its replay)
                scheduler.last_epoch -= 1
                scheduler.step()
                bar.set_description(f"epoch {epoch + 1}/{planned}")
                if progress and dinfo.is_main:
                    tqdm.write(plan.message())
        epochs_run += 1
        last_loss = sums.get("loss", float("nan")) / max(n_steps, 1)
        row = {"epoch": epoch + 1, **{k2: v / max(n_steps, 1) for k2, v in sums.items()}}
        row["loss"] = last_loss
        deploy = ema.ema if ema is not None else model
        is_last = epoch + 1 == planned
        if limit_s is not None and not is_last:
            now_s = time.perf_counter() - t_start + earlier_s
            validates_now = (epoch + 1) % cfg.val_every == 0
            epoch_s = steps_per_epoch * clock.step_s()
            stop = float(must_stop(now_s, validates_now, epoch_s, val_s, limit_s))
            if broadcast_float(stop, dinfo):
                is_last = stopped_early = True
                fixed_epochs = epoch + 1
                if progress and dinfo.is_main:
                    tqdm.write(
                        f"time_limit {cfg.time_limit:g} min: another epoch would end past it; "
                        f"stopping after epoch {epoch + 1} of {planned} (learning rate "
                        "not fully decayed)"
                    )
        if dinfo.is_main:
            row.update(dict.fromkeys(("map50", "map50_95", "P", "R"), float("nan")))
            validated = (epoch + 1) % cfg.val_every == 0 or is_last
            if validated:
                t_val = time.perf_counter()
                ev = validate(deploy, names, cfg, val_split, device)
                val_s = time.perf_counter() - t_val
                row.update(map50=ev.map50, map50_95=ev.map50_95, P=ev.precision, R=ev.recall)
            row["lr"] = scheduler.get_last_lr()[0]
            row["seconds"] = time.perf_counter() - t_start + earlier_s  # across resumes
            fitness = row["map50_95"]
            state = {
                **run_meta,
                "model": deploy.state_dict(),
                "raw_model": model.state_dict(),
                "optimizer": optimizer.state_dict(),
                "scheduler": scheduler.state_dict(),
                "ema": ema.state_dict() if ema is not None else None,
                "scaler": scaler.state_dict(),
                "epoch": epoch,
                "planned_epochs": fixed_epochs,
                "train_seconds": row["seconds"],
                "val_seconds": val_s,
                "best_map": max(best, fitness if not math.isnan(fitness) else -1.0),
                "metrics": {k2: float(v) for k2, v in row.items()},
            }
            # best.pt before last.pt: last.pt's best_map then never names a model that is
            # not on disk (a run stopped between the two redoes this epoch on --resume)
            if (not math.isnan(fitness) and fitness > best) or not best_path.exists():
                best = max(best, fitness if not math.isnan(fitness) else -1.0)
                save_checkpoint(best_path, state)
            save_checkpoint(last_path, state)
            append_row(csv_path, row)
            plot_curves(csv_path, png_path)
            if progress:
                val = (
                    f"val mAP50 {row['map50']:.3f}  mAP50-95 {row['map50_95']:.3f}"
                    if validated
                    else f"(validation every {cfg.val_every} epochs)"
                )
                tqdm.write(f"epoch {epoch + 1}/{planned}: loss {last_loss:.3f}  {val}")
        barrier(dinfo)
        if is_last:
            break
    return TrainResult(
        out,
        best_path,
        last_path,
        epochs_run,
        best if best >= 0 else float("nan"),  # -1: no validation gave a figure (no balls)
        ev,
        [[float(a), float(b)] for a, b in np.asarray(anchors)],
        anchor_fit,
        time.perf_counter() - t_start,
        first_loss,
        last_loss,
        step_mode,
        plan,
        stopped_early,
    )


def _run_line(
    cfg: TrainConfig,
    ds: BallDataset,
    n_val_split: int,
    planned: int,
    fixed_epochs: int | None,
    device: torch.device,
    dinfo: DistInfo,
    amp_dtype: torch.dtype | None,
) -> str:
    """The run's first line: model, data, epochs (and why that many), device, precision."""
    limit = f" (time_limit {cfg.time_limit:g} min)" if cfg.time_limit is not None else ""
    if fixed_epochs is not None and fixed_epochs != cfg.epochs:
        limit += f" (fixed by the run's time limit; the config asks {cfg.epochs})"
    joined = f" from {ds.n_splits_used} splits" if ds.n_splits_used > 1 else ""
    precision = {torch.float16: "float16", torch.bfloat16: "bfloat16"}.get(amp_dtype, "float32")
    precision += ", channels-last" if cfg.channels_last else ""
    return (
        f"training {cfg.model.arch} YOLOv2 on {len(ds)} images{joined} "
        f"({cfg.val_images(n_val_split)} val) for {planned} epochs{limit}: {device}, "
        f"{torch.get_num_threads()} threads x {dinfo.world_size} process(es), {precision}"
    )


def _diverged(loss: float, epoch: int, step: int, lr: float, last_path: Path) -> TrainingError:
    """The error of a loss that is not finite at (0-based) ``epoch`` and ``step``.

    float16's scaler skips steps whose gradients overflow; a forward that is not finite has
    already put itself into the batch-norm statistics, so the run cannot go on.
    """
    kept = (
        f"{last_path.name} holds epoch {epoch} as it ended"
        if epoch > 0
        else "no epoch ended, so nothing was written"
    )
    return TrainingError(
        f"training diverged: loss {loss} at epoch {epoch + 1}, step {step + 1} "
        f"(lr {lr:.2e}); {kept}: check the data, or train with a lower optim.lr (a new --out)"
    )


def _run_meta(
    cfg: TrainConfig,
    fingerprint: dict[str, object],
    scenes: SceneRecord,
    names: list[str],
    anchors: np.ndarray,
) -> dict:
    """What every checkpoint of the run holds first: the configs, the data's fingerprint
    (training/resume.py), the scenes it trains on (vlink.data.scenes), the class names and
    the anchors [input px], all loadable with ``torch.load(..., weights_only=True)``."""
    return {
        "model_config": cfg.model.model_dump(mode="json"),
        "post_config": cfg.post.model_dump(mode="json"),
        "train_config": cfg.model_dump(mode="json"),
        "data": fingerprint,
        "train_scenes": scenes,
        "class_names": names,
        "anchors": torch.tensor(anchors, dtype=torch.float32),
    }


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


def _pending_decode_seconds(ds: BallDataset, share: int) -> float:
    """Seconds this process will still spend decoding images into the cache in the first
    epoch: the mean decode so far times the images of its ``share`` not cached yet. Zero
    without a cache, or when loader workers decode (their time is in the steps)."""
    n = ds.n_cached
    return ds.decode_seconds / n * max(0, share - n) if n else 0.0
