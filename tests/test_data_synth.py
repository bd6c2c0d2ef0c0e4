"""End-to-end `vlink synth`: geometry of the labels, COCO validity, byte determinism across
runs / workers / shards, resume after a kill, and one-line errors for bad input."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from vlink.cli import main as cli_main
from vlink.config import load_config
from vlink.data.config import SynthConfig
from vlink.data.dataset import DatasetSplit
from vlink.data.synth_job import run
from vlink.geometry import depth_to_points, transform_points

# pycocotools 2.0 calls numpy's __array__ without copy=: numpy 2 warns on every mask
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning:pycocotools")

FRAMES = 8
CLEAN = ["noise.enabled=false"]


def cfg_of(overrides: list[str]) -> SynthConfig:
    return load_config(SynthConfig, None, [f"frames={FRAMES}", *overrides])


def tree_hash(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def fit_sphere(pts: np.ndarray) -> tuple[np.ndarray, float]:
    A = np.c_[2 * pts, np.ones(len(pts))]
    sol = np.linalg.lstsq(A, (pts**2).sum(1), rcond=None)[0]
    return sol[:3], float(np.sqrt(sol[3] + sol[:3] @ sol[:3]))


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("clean")
    res = run(cfg_of(CLEAN), out, workers=1)
    assert res.complete and res.made == FRAMES
    return out


@pytest.fixture(scope="module")
def noisy(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("noisy")
    assert run(cfg_of([]), out, workers=1).complete
    return out


def all_labels(root: Path):
    for split in ("train", "val", "test"):
        ds = DatasetSplit(root / split)
        for i in range(len(ds)):
            yield ds, i


def sphere_errors(root: Path, min_pixels: int = 0, gate: float | None = None):
    """(centre error, radius error, pixels) [m] of the oracle-mask sphere fit, every labelled
    ball. ``gate``: keep only pixels with |z - median z| < gate * radius (drops the background
    depths that lateral noise and flying pixels bring inside the mask)."""
    errs = []
    for ds, i in all_labels(root):
        f = ds[i]
        H, W = f.depth_m.shape
        for lab in f.labels:
            pts, _, _ = depth_to_points(f.depth_m, f.K, lab.mask(H, W))
            if gate is not None and len(pts):
                pts = pts[np.abs(pts[:, 2] - np.median(pts[:, 2])) < gate * lab.radius]
            if len(pts) < max(min_pixels, 4):
                continue
            c, r = fit_sphere(pts)
            errs.append((np.linalg.norm(c - lab.center_cam), abs(r - lab.radius), len(pts)))
    return np.array(errs)


def test_layout_and_provenance(clean):
    meta = json.loads(
        json.dumps(__import__("yaml").safe_load((clean / "dataset.yaml").read_text()))
    )
    assert meta["seed"] == 0 and meta["frames"] == FRAMES
    assert meta["renderer"] in ("egl", "tiny")
    assert meta["config"]["noise"]["enabled"] is False
    assert sum(c["images"] for c in meta["counts"].values()) == FRAMES
    ds = DatasetSplit(clean / "train")
    f = ds[0]
    light = ds.images[0]["light"]  # the frame's light, shadow flag included
    assert set(light) >= {"direction", "color", "ambient", "shadow"}
    assert isinstance(light["shadow"], bool)
    assert f.rgb.shape == (424, 512, 3) and f.rgb.dtype == np.uint8
    assert f.depth_m.shape == (424, 512)
    assert ds.images[0]["depth_scale"] == 0.001
    assert ds.class_names == ["blue_ball", "red_ball", "yellow_ball", "white_ball"]
    assert (clean / "config.yaml").is_file()


def test_noise_off_sphere_fit_matches_labels_within_0p2mm(clean):
    """Every labelled ball: the depth pixels in its mask (uint16 mm files, stored K) fit a
    sphere on center_cam and radius. Depth files hold whole millimetres, so caps of fewer
    than 150 pixels are too small to resolve 0.2 mm and are checked at 1 mm."""
    e = sphere_errors(clean)
    assert len(e) >= 10
    big = e[:, 2] >= 150
    assert big.sum() >= 5
    assert e[big, 0].max() < 2e-4, e[big]
    assert e[big, 1].max() < 2e-4, e[big]
    assert e[:, 0].max() < 1e-3 and e[:, 1].max() < 1e-3


def test_center_world_is_T_world_cam_of_center_cam(clean):
    for ds, i in all_labels(clean):
        T = np.asarray(ds.images[i]["T_world_cam"])
        for lab in ds.labels(i):
            assert np.allclose(transform_points(T, lab.center_cam), lab.center_world, atol=1e-9)


def test_boxes_are_tight_boxes_of_masks(clean):
    for ds, i in all_labels(clean):
        for lab in ds.labels(i):
            m = lab.mask(424, 512)
            rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
            assert list(lab.box_xyxy) == [cols[0], rows[0], cols[-1] + 1, rows[-1] + 1]
            assert lab.area == m.sum()
            assert 0 < lab.visible_fraction <= 1
            assert lab.iscrowd == (m.sum() < 40)


def test_coco_loads_and_gt_scores_map_1(clean):
    for split in ("train", "val", "test"):
        gt = COCO(str(clean / split / "annotations.json"))
        dets = [
            {"image_id": a["image_id"], "category_id": a["category_id"], "bbox": a["bbox"],
             "score": 1.0}
            for a in gt.dataset["annotations"]
            if not a["iscrowd"]
        ]  # fmt: skip
        if not dets:
            continue
        ev = COCOeval(gt, gt.loadRes(dets), "bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
        assert ev.stats[0] == pytest.approx(1.0)


def test_noise_on_sphere_fit_error_is_bounded(noisy, capsys):
    """The same oracle-mask algebraic fit on default-noise depth: median / p95 reported, bounded
    loosely (the localizer's robust fit does better)."""
    raw = sphere_errors(noisy, min_pixels=150)
    gated = sphere_errors(noisy, min_pixels=150, gate=0.8)
    assert len(raw) >= 5 and len(gated) >= 5
    for name, e in (("all mask pixels", raw), ("depth-gated", gated)):
        med, p95 = np.median(e[:, 0]), np.percentile(e[:, 0], 95)
        with capsys.disabled():
            print(f"\n[noise on, {name}] sphere-fit centre error median {med * 1e3:.2f} mm, "
                  f"p95 {p95 * 1e3:.2f} mm; radius error median {np.median(e[:, 1]) * 1e3:.2f} "
                  f"mm; {len(e)} balls")  # fmt: skip
    # background depths inside the mask wreck a plain least-squares fit ...
    assert np.median(raw[:, 0]) > np.median(gated[:, 0])
    # ... a depth gate alone brings it to about a centimetre (lateral noise flattens the rim)
    assert np.median(gated[:, 0]) < 0.02 and np.percentile(gated[:, 0], 95) < 0.05


def test_same_seed_same_bytes_other_seed_differs(clean, tmp_path):
    again = tmp_path / "again"
    run(cfg_of(CLEAN), again, workers=1)
    assert tree_hash(again) == tree_hash(clean)
    other = tmp_path / "other"
    run(cfg_of([*CLEAN, "seed=1"]), other, workers=1)
    a, b = tree_hash(clean), tree_hash(other)
    assert a["train/rgb/000000.png"] != b["train/rgb/000000.png"]


@pytest.mark.slow
def test_two_workers_and_two_shards_give_the_same_bytes(clean, tmp_path):
    two = tmp_path / "two"
    run(cfg_of(CLEAN), two, workers=2)
    assert tree_hash(two) == tree_hash(clean)
    sharded = tmp_path / "sharded"
    r0 = run(cfg_of(CLEAN), sharded, workers=1, shard=(0, 2))
    assert not r0.complete and r0.made == FRAMES // 2
    r1 = run(cfg_of(CLEAN), sharded, workers=1, shard=(1, 2))
    assert r1.complete
    assert tree_hash(sharded) == tree_hash(clean)


def test_shards_in_separate_folders_merge(clean, tmp_path):
    """Shards made on other machines: copy their files into one folder, then --merge."""
    a, b = tmp_path / "a", tmp_path / "b"
    assert not run(cfg_of(CLEAN), a, workers=1, shard=(0, 2)).complete
    assert not run(cfg_of(CLEAN), b, workers=1, shard=(1, 2)).complete
    assert cli_main(["synth", "--out", str(a), "--merge", "--quiet"]) == 2  # b's frames missing
    shutil.copytree(b, a, dirs_exist_ok=True, ignore=shutil.ignore_patterns("annotations.json"))
    assert cli_main(["synth", "--out", str(a), "--merge", "--quiet"]) == 0
    assert tree_hash(a) == tree_hash(clean)


def test_resume_after_half_written_frame(clean, tmp_path):
    """A killed run leaves a .tmp file and a frame without its label file: resuming removes the
    leftover, redoes just that frame, and ends with the same bytes."""
    out = tmp_path / "resume"
    shutil.copytree(clean, out)
    (out / "train" / "labels" / "000002.json").unlink()
    leftover = out / "train" / "rgb" / ".tmp-000002.png.abc123"  # of the frame to redo,
    leftover.write_bytes(b"\x89PNG half")  # killed a moment ago: removed as it is redone
    old = out / "train" / "depth" / ".tmp-000001.png.xyz789"  # of a finished frame,
    old.write_bytes(b"\x89PNG half")
    os.utime(old, (time.time() - 3600, time.time() - 3600))  # from a run an hour ago
    live = out / "train" / "rgb" / ".tmp-000005.png.def456"  # young: maybe a live shard's
    live.write_bytes(b"\x89PNG being written")
    (out / "train" / "annotations.json").unlink()
    (out / "dataset.yaml").unlink()
    res = run(cfg_of(CLEAN), out, workers=1)
    assert res.made == 1 and res.skipped == FRAMES - 1 and res.complete
    assert live.exists() and not leftover.exists() and not old.exists()
    live.unlink()
    assert tree_hash(out) == tree_hash(clean)


@pytest.mark.parametrize(
    "damage",
    [
        b'{"image": 5}',
        b"[]",
        b'{"image": {"id": 1',
        b'{"image": {"id": 2}, "annotations": []}',
        b'{"image": {}, "annotations": [5]}',
    ],
)
def test_a_damaged_label_file_is_named_and_remade_once_deleted(clean, tmp_path, capsys, damage):
    """A label file marks its frame finished: a damaged one is named in one line with what
    to do, and deleting it makes that frame again, byte for byte."""
    out = tmp_path / "damaged"
    shutil.copytree(clean, out)
    label = out / "train" / "labels" / "000001.json"
    label.write_bytes(damage)
    assert cli_main(["synth", "--out", str(out), "--merge", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "000001.json" in err
    assert "delete it and run the same command again" in err
    label.unlink()
    res = run(cfg_of(CLEAN), out, workers=1)
    assert res.made == 1 and res.complete
    assert tree_hash(out) == tree_hash(clean)


#: ``vlink synth`` whose third frame stops half-written (colour on disk, depth and label
#: not) and says "ready": the test kills it there, at a point it chose, not at whatever
#: point a race against the frames' speed reached
KILLED_IN_FRAME_3 = """
import sys, time
import vlink.data.generate as generate
from vlink.data import writer
from vlink.cli import main

real, written = generate.write_frame, []


def write_frame(out, split, local, rgb, depth_m, image, annotations):
    if len(written) == 2:
        name = writer.frame_name(local)
        writer.write_rgb_png(out / split / "rgb" / f"{name}.png", rgb, durable=False)
        print("ready", flush=True)
        time.sleep(600)
    real(out, split, local, rgb, depth_m, image, annotations)
    written.append(local)


generate.write_frame = write_frame
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow
def test_kill_mid_run_then_resume(clean, tmp_path):
    """SIGKILL while the third frame is being written: two frames finished, the third with
    its colour file and no label. Resuming keeps the two, redoes the rest, and ends with
    the clean run's bytes."""
    out = tmp_path / "killed"
    cmd = [sys.executable, "-c", KILLED_IN_FRAME_3, "synth", "--out", str(out), "--workers",
           "1", "--quiet", f"frames={FRAMES}", *CLEAN]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready", "vlink synth ended before frame 3"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert len(list(out.glob("*/labels/*.json"))) == 2
    res = run(cfg_of(CLEAN), out, workers=1)
    assert res.complete and res.skipped == 2 and res.made == FRAMES - 2
    assert tree_hash(out) == tree_hash(clean)


def test_another_config_into_the_same_folder_is_refused(clean, capsys):
    rc = cli_main(["synth", "--out", str(clean), "--quiet", f"frames={FRAMES}"])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert "another config" in err and len(err.splitlines()) == 1
    assert "noise.enabled: False there, True now" in err  # it names the key that differs


def test_the_same_config_written_another_way_resumes(tmp_path):
    """A comment, or a key left out that the default fills, is the same config: the run goes
    on (nothing to make) rather than calling it another dataset's."""
    import shutil

    from vlink.data.writer import config_mismatch

    out = tmp_path / "d"
    run(cfg_of(CLEAN), out, workers=1, frames=2)
    cfg_path = out / "config.yaml"
    text = cfg_path.read_text()
    cfg_path.write_text("# made for the walkthrough\n" + text.replace("  test: 0.1\n", ""))
    assert "test: 0.1" in text and config_mismatch(cfg_path, cfg_of([*CLEAN, "frames=2"])) == ""
    res = run(cfg_of(CLEAN), out, workers=1, frames=2)
    assert res.complete and res.made == 0
    shutil.rmtree(out)


def test_another_jobs_folder_is_not_taken_for_a_dataset(tmp_path, capsys):
    out = tmp_path / "report"
    out.mkdir()
    (out / "config.yaml").write_text("methods: [sphere]\nmax_frames: 3\n")
    assert cli_main(["synth", "--out", str(out), "--quiet", "frames=2", *CLEAN]) == 2
    err = capsys.readouterr().err.strip()
    assert "not a vlink synth dataset's" in err and len(err.splitlines()) == 1, err
    assert cli_main(["synth", "--out", str(out), "--merge", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "is a vlink eval-loc report (its config.yaml)" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize(
    "args, needle",
    [
        (["balls.radius_mx=0.1"], "balls.radius_mx: unknown key"),
        (["balls.radius_min=-0.01"], "balls.radius_min"),
        (["classes=[]"], "at least one ball class"),
        (["camera.renderer=vulkan"], "camera.renderer"),
        (["--shard", "3/2"], "--shard"),
    ],
)
def test_bad_input_is_one_line_error(tmp_path, capsys, args, needle):
    rc = cli_main(["synth", "--out", str(tmp_path / "o"), "--quiet", *args])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and needle in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "o").exists()  # nothing written before the config is valid


def test_unwritable_output_folder_is_one_line_error(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    targets = [blocker / "out"]
    if os.geteuid() != 0:  # root writes through permission bits
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        targets.append(ro / "out")
    for target in targets:
        rc = cli_main(["synth", "--out", str(target), "--quiet", "frames=2", *CLEAN])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and "output folder" in err and len(err.splitlines()) == 1, err
