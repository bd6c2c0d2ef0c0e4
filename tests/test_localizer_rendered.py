"""Localisation on frames rendered by ``vlink synth`` (Kinect v2 noise on), and ``eval-loc``."""

from __future__ import annotations

import numpy as np
import pytest

from vlink.config import load_config
from vlink.data.dataset import DatasetSplit
from vlink.data.synth_job import run as synth
from vlink.errors import ConfigError
from vlink.jobs import default_path
from vlink.localizer import localize, to_world
from vlink.localizer.eval import Sample, summarize_group
from vlink.localizer.eval_job import EvalLocConfig, _line, headline_best, main
from vlink.localizer.eval_job import run as eval_loc

FRAMES = 24


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    from vlink.data.config import SynthConfig

    out = tmp_path_factory.mktemp("loc_synth")
    cfg = load_config(
        SynthConfig,
        default_path("configs/data/kinect2_balls.yaml"),
        ["splits.train=0", "splits.val=0", "splits.test=1", f"frames={FRAMES}", "seed=0"],
    )
    synth(cfg, out, workers=1)
    return out / "test"


@pytest.fixture(scope="module")
def report(split, tmp_path_factory):
    cfg = EvalLocConfig(
        data=str(split),
        out=str(tmp_path_factory.mktemp("loc_report")),
        methods=["sphere", "kmeans", "kmeans+bc", "bbox_center"],
        jitter=[0.2],
    )
    return eval_loc(cfg, progress=False)


@pytest.mark.slow
def test_sphere_meets_its_targets_on_rendered_frames(report):
    """GT boxes: median <= 3 mm, p95 <= 10 mm; GT boxes jittered by 0.2: median <= 5 mm."""
    gt, jit = report.metrics["gt"]["sphere"], report.metrics["jitter0.2"]["sphere"]
    assert report.balls >= 50
    assert gt["median_mm"] <= 3.0 and gt["p95_mm"] <= 10.0, gt
    assert jit["median_mm"] <= 5.0, jit
    assert gt["failure_rate"] <= 0.1 and jit["failure_rate"] <= 0.1


def test_naive_methods_sit_in_front_of_the_centre(report):
    """The paper's centroid ~2r/3 and the box-centre pixel ~r in front (r = 3..10 cm)."""
    m = report.metrics["gt"]
    assert m["kmeans"]["along_median_mm"] < -15
    assert m["bbox_center"]["along_median_mm"] < m["kmeans"]["along_median_mm"]
    assert abs(m["kmeans+bc"]["along_median_mm"]) < abs(m["kmeans"]["along_median_mm"]) / 3
    assert abs(m["sphere"]["along_median_mm"]) < 2.0


def test_report_files(report):
    for name in ("report", "metrics", "samples", "error_cdf", "error_vs_depth", "config"):
        assert report.outputs[name].is_file(), name
    text = report.outputs["report"].read_text()
    assert "no --model" in text and "non-crowd" in text
    assert (report.out / "error_vs_jitter.png").stat().st_size > 10_000


def test_world_frame_estimate_matches_the_label(split):
    frame = DatasetSplit(split)[0]
    checked = 0
    for lb in frame.labels:
        if lb.iscrowd or lb.visible_fraction < 0.8:
            continue
        est = localize(frame.depth_m, lb.box_xyxy, frame.K, "sphere")
        w = to_world(est, frame.T_world_cam)
        assert np.linalg.norm(w.center - lb.center_world) < 0.01
        R = frame.T_world_cam[:3, :3]
        assert np.allclose(w.cov, R @ est.cov @ R.T)
        assert np.allclose(np.linalg.eigvalsh(w.cov), np.linalg.eigvalsh(est.cov), atol=1e-12)
        checked += 1
    assert checked >= 1


def test_cli_main_and_bad_config(split, tmp_path, capsys):
    out = tmp_path / "r"
    rc = main(["--data", str(split), "--out", str(out), "--methods", "sphere",
               "--jitter", "0,0.1", "--max-frames", "2", "--quiet"])  # fmt: skip
    assert rc == 0 and (out / "report.md").is_file() and (out / "config.yaml").is_file()
    assert "vlink eval-loc" in capsys.readouterr().out
    with pytest.raises(ConfigError, match="methods"):
        main(["--data", str(split), "--out", str(out), "--methods", "centroid"])
    with pytest.raises(ConfigError, match="unknown key"):
        main(["--data", str(split), "--out", str(out), "jiter=[0.1]"])
    with pytest.raises(ConfigError, match=r"method_options\.sphere"):
        main(["--data", str(split), "--out", str(out), "method_options={sphere: {window: 3}}"])
    from vlink.cli import main as vlink

    assert vlink(["eval-loc", "--data", str(tmp_path / "none"), "--out", str(out)]) == 2
    # bands the balls (1-2 m) are not in: the empty by-depth table is said to be empty
    rc = main(["--data", str(split), "--out", str(tmp_path / "far"), "--methods", "sphere",
               "--max-frames", "2", "--quiet", "depth_bands=[3, 4]"])  # fmt: skip
    said = capsys.readouterr().out
    assert rc == 0 and "balls lie outside depth_bands [3, 4) m" in said
    assert "(which is empty)" in said
    assert "(which is empty)" in (tmp_path / "far" / "report.md").read_text()


def test_detector_source_matches_boxes_and_counts_misses(split):
    """The detector source through evaluate_frame: matched at IoU 0.5, misses counted."""
    from vlink.detector import Detection
    from vlink.localizer.eval import evaluate_frame

    frame = DatasetSplit(split)[1]
    labels = [lb for lb in frame.labels if not lb.iscrowd]
    assert len(labels) >= 2
    dets = [Detection(lb.box_xyxy + 1.0, 0.9, lb.class_id, lb.class_name) for lb in labels[1:]]
    dets.append(Detection(np.array([0.0, 0.0, 30.0, 30.0]), 0.95, 0, "blue_ball"))  # false positive
    methods = {"sphere": {"method": "sphere"}}
    samples, n, missed = evaluate_frame(frame, methods, [], np.random.default_rng(0), dets)
    det = [s for s in samples if s.source == "detector"]
    assert n == len(labels) and missed == 1 and len(det) == len(labels) - 1
    assert {s.ann_id for s in det} == {lb.id for lb in labels[1:]}


def test_a_stopped_eval_loc_leaves_no_folder_behind(split, tmp_path, monkeypatch, capsys):
    """Ctrl-C in the frame loop: the report folder is made only when the report is written,
    so an interrupted run left an empty one before."""
    import vlink.localizer.eval_job as job
    from vlink.cli import main as vlink

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(job, "evaluate_frame", stopped)
    out = tmp_path / "reports" / "r"
    assert vlink(["eval-loc", "--data", str(split), "--out", str(out), "--quiet"]) == 130
    assert "this job does not resume" in capsys.readouterr().err
    assert not (tmp_path / "reports").exists()


def _sample(i: int, reason: str = "", err_m: float = 0.002) -> Sample:
    return Sample(
        "gt", 0.0, "sphere", i, i, "blue_ball", 1.5, 0.05, 1.0, not reason, reason,
        *((err_m, 0.0, 0.0) if not reason else ()),
    )  # fmt: skip


def test_balls_outside_the_depth_bands_are_counted_once_each():
    from vlink.localizer.eval_job import outside_bands

    near = [_sample(i) for i in range(3)]  # depth 1.5 m
    far = [Sample(**{**_sample(7).__dict__, "depth_m": 5.0, "method": m}) for m in ("a", "b")]
    assert outside_bands(near, [0.5, 4.5]) is None
    assert outside_bands(near + far, [0.5, 2.0, 4.5]).startswith(
        "1 of 4 balls lie outside depth_bands [0.5, 4.5) m"
    )


def test_failure_reasons_of_one_kind_count_together_and_add_up():
    """A reason's figures differ from ball to ball; the report counts its kind, and the
    counts listed add up to the failures (the rest under "other reasons")."""
    fails = [f"fitted ball explains {100 + i} of the 300 box pixels (needs 50%)" for i in range(6)]
    fails += ["depth in the box is flat: no ball (plane RMS 1.0 mm, sphere RMS 0.9 mm)"] * 2
    fails += [f"kind {k}: detail" for k in "abcde"]
    fails += ["centre too uncertain: sigma 12 mm; with the box radius 5.0 cm: 9 inliers"]
    m = summarize_group([_sample(0), *(_sample(i + 1, r) for i, r in enumerate(fails))])
    assert m["n_failed"] == len(fails) == sum(m["failure_reasons"].values())
    assert list(m["failure_reasons"].items())[:2] == [
        ("fitted ball explains # of the # box pixels", 6),
        ("depth in the box is flat", 2),
    ]
    assert m["failure_reasons"]["other reasons"] == 3  # 14 failures of 8 kinds, 5 listed


def test_the_headline_says_how_many_boxes_the_best_median_leaves_out(tmp_path):
    """The most accurate method is ranked by its median over the estimates it gave, so the
    headline names its share of boxes without one; a method without any reads n/a."""
    samples = [_sample(i, err_m=0.001) for i in range(3)] + [_sample(9, "box 0 px wide")]
    metrics = {"gt": {"sphere": summarize_group(samples)}}
    assert "failed 25.0 %" in _line(metrics["gt"]["sphere"])
    assert _line(summarize_group([_sample(0, "box 0 px wide")])).startswith("median n/a")
    assert headline_best(metrics, "gt") == {
        "most accurate (median, gt boxes)": "sphere (1.0 mm; no estimate for 25.0 % of the boxes)"
    }


def test_eval_loc_says_when_the_model_was_trained_on_the_frames(split, tmp_path, capsys):
    """This split is seed 0's frames 0-23, which the shipped model trained on (its
    train_scenes: seed 0 frames 0-3199): the job says so, and so does its report."""
    model = default_path("models/yolov2_balls.onnx")
    cfg = EvalLocConfig(
        data=str(split), out=str(tmp_path / "loc"), methods=["bbox_center"], jitter=[],
        model=str(model), max_frames=2,
    )  # fmt: skip
    res = eval_loc(cfg, progress=False)
    err = capsys.readouterr().err
    assert "2 of the 2 images scored" in err and "seed 0 frames 0-3199" in err  # max_frames
    report = "\n".join(p.read_text() for p in res.outputs.values() if p.suffix == ".md")
    assert "2 of the 2 frames are scenes the model was trained on" in report
