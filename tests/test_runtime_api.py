"""The public surface of vlink.runtime, its configs and its jobs' one-line errors."""

from __future__ import annotations

import subprocess
import sys

import pytest

import vlink.runtime as rt
from vlink.config import load_config
from vlink.errors import ConfigError, ModelError, VlinkError
from vlink.jobs import default_path
from vlink.runtime.perceive_job import PerceiveConfig
from vlink.runtime.perception import RuntimePerceptionConfig, runtime_config


def test_every_public_name_imports():
    for name in rt.__all__:
        assert getattr(rt, name) is not None, name
    with pytest.raises(AttributeError):
        rt.not_a_name  # noqa: B018
    assert issubclass(rt.ProtocolError, VlinkError) and issubclass(rt.TransportError, VlinkError)


def test_shipped_configs_load():
    cfg = load_config(PerceiveConfig, default_path("configs/runtime/perceive.yaml"))
    assert cfg.perception.obstacle_classes == ("blue_ball",) and cfg.transport.host == "127.0.0.1"
    from vlink.study.config import TeleopConfig

    demo = load_config(TeleopConfig, default_path("configs/runtime/demo.yaml"))
    assert runtime_config(demo.perception).method == "sphere"


@pytest.mark.parametrize(
    "override, key",
    [
        ("perception.method=hough", "perception.method"),
        ("transport.host=0.0.0.0", "transport.host"),
        ("perception.faults.drop_frac=1.5", "perception.faults.drop_frac"),
        ("perception.tracking.radius_range=[0.2, 0.1]", "perception.tracking.radius_range"),
        ("perception.obstacle_classes=[]", "perception.obstacle_classes"),
        ("perception.nonsense=1", "perception.nonsense"),
    ],
)
def test_bad_values_name_their_key(override, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config(PerceiveConfig, None, [override])


def test_detector_mapping_of_the_controller_config_is_validated():
    from vlink.study.config import TeleopConfig

    with pytest.raises(ConfigError, match=r"perception\.detector\.latency: unknown key"):
        load_config(TeleopConfig, None, ["perception.detector.latency=1"])  # at load
    ok = TeleopConfig.model_validate({"perception": {"delay_s": 0.1, "detector": {"mode": "tcp"}}})
    rc = runtime_config(ok.perception)
    assert isinstance(rc, RuntimePerceptionConfig) and rc.latency_s == 0.1 and rc.mode == "tcp"


def test_the_shipped_teleop_config_keeps_the_detectors_latency():
    """teleop.yaml writes the oracle's defaults out (delay_s: 0.0); only a value the user
    changed stands for the detector's latency_s (0.05 by default)."""
    from vlink.study.config import TeleopConfig

    teleop = default_path("configs/sim/teleop.yaml")
    assert runtime_config(load_config(TeleopConfig, teleop).perception).latency_s == 0.05
    cfg = load_config(TeleopConfig, teleop, ["perception.delay_s=0.033", "perception.rate_hz=15"])
    rc = runtime_config(cfg.perception)
    assert rc.latency_s == 0.033 and rc.rate_hz == 15


def test_perceive_refuses_two_addresses():
    with pytest.raises(ConfigError, match=r"vlink perceive serves on transport \(e\.g\."):
        load_config(
            PerceiveConfig, default_path("configs/runtime/perceive.yaml"),
            ["perception.transport.port=6001"],
        )  # fmt: skip


def test_tcp_perception_serves_one_controller_process():
    from vlink.study.config import TeleopConfig
    from vlink.study.study import study_workers

    def cfg(workers):
        return TeleopConfig.model_validate(
            {"perception_kind": "detector", "workers": workers,
             "perception": {"detector": {"mode": "tcp"}}}
        )  # fmt: skip

    assert study_workers(cfg(0)) == 1 and study_workers(cfg(1)) == 1
    with pytest.raises(ConfigError, match=r"workers=2, but perception\.detector\.mode=tcp"):
        study_workers(cfg(2))
    local = TeleopConfig.model_validate({"perception_kind": "detector", "workers": 2})
    assert study_workers(local) == 2


def test_a_study_checks_its_perception_before_the_first_episode(tmp_path, capsys):
    """A misspelt perception.detector key is refused with the oracle too (it used to be saved
    with the run), and a tcp detector without its vlink perceive stops the study at once
    (it used to run every episode blind and report them as usual)."""
    import socket

    from vlink.cli import main

    out = tmp_path / "run"
    assert main(["run", "--episodes", "1", "--out", str(out),
                 "perception.detector.modle=x.onnx"]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert "perception.detector" in err and "modle" in err and len(err.splitlines()) == 1, err
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["run", "--perception", "detector", "--episodes", "1", "--out", str(out),
                 "perception.detector.mode=tcp", f"perception.detector.transport.port={port}",
                 "perception.detector.transport.connect_wait_s=0.3"]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert f"no vlink perceive answered at 127.0.0.1:{port} within 0.3 s" in err, err
    assert len(err.splitlines()) == 1
    assert not (out / "summary.json").exists()
    # the server's keys given to a tcp study: taken and ignored before
    assert main(["run", "--perception", "detector", "--episodes", "1", "--out", str(out),
                 "perception.detector.mode=tcp", "perception.detector.faults.drop_frac=0.3",
                 "perception.detector.tracking={motion: constant_velocity}"]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert ("perception.detector.faults.drop_frac, perception.detector.tracking.motion: with "
            "mode: tcp these are the perception server's") in err  # fmt: skip


def test_the_oracle_checks_only_the_detector_sections_own_keys() -> None:
    """perception.rate_hz may be 200 for the oracle (the detector's own limit is 120): a
    detector section beside it is checked for its keys only. connect_wait_s=0 skips the
    wait for vlink perceive."""
    from vlink.study.config import TeleopConfig
    from vlink.study.preflight import check_study_perception

    cfg = TeleopConfig.model_validate(
        {"perception": {"rate_hz": 200.0, "detector": {"method": "sphere"}}}
    )
    check_study_perception(cfg)  # no error
    tcp = TeleopConfig.model_validate(
        {"perception_kind": "detector", "workers": 1, "perception": {"detector": {
            "mode": "tcp", "transport": {"port": 1, "connect_wait_s": 0}}}}
    )  # fmt: skip
    check_study_perception(tcp)  # returns at once, nothing listens on port 1


def test_an_obstacle_class_the_model_lacks_is_refused():
    import numpy as np

    from vlink.runtime.pipeline import PerceptionPipeline

    class Named:
        class_names = ("blue_ball", "red_ball")

    rc = RuntimePerceptionConfig(obstacle_classes=("blue_bal",))
    with pytest.raises(ConfigError, match=r"obstacle_classes: \['blue_bal'\] not among"):
        PerceptionPipeline(Named(), rc, np.random.default_rng(0))


def test_missing_model_is_a_one_line_error(tmp_path):
    from vlink.study.config import TeleopConfig
    from vlink.study.demo_job import check_model

    missing = tmp_path / "none.onnx"
    cfg = TeleopConfig.model_validate({"perception": {"detector": {"model": str(missing)}}})
    with pytest.raises(ModelError, match=r"none\.onnx"):
        check_model(cfg)
    relative = TeleopConfig.model_validate({"perception": {"detector": {"model": "none.onnx"}}})
    with pytest.raises(ModelError, match=r"'none\.onnx' not found"):
        check_model(relative)
    shipped = {"perception": {"detector": {"model": "models/none.onnx"}}}
    with pytest.raises(
        ModelError, match=r"'models/none\.onnx' \(here or as '/.*/none\.onnx'\) not"
    ):
        check_model(TeleopConfig.model_validate(shipped))  # as given, then the shipped folder
    out = subprocess.run(
        [sys.executable, "-m", "vlink.cli", "demo", f"perception.detector.model={missing}"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 2
    # pybullet prints its build banner when vlink.controller imports it; the rest is one line
    err = [ln for ln in out.stderr.splitlines() if ln.strip() and "pybullet build" not in ln]
    assert len(err) == 1 and "none.onnx" in err[0] and "not found" in err[0], out.stderr


def test_reset_keeps_counting_track_ids_and_restart_numbers_them_from_0():
    """A reset between episodes forgets the tracks but never reuses an id in the process; a
    restart (a replay's new recording) is a new pipeline: no tracks, ids from 0, the
    config's tracking and obstacle classes kept."""
    import numpy as np

    from vlink.runtime.pipeline import PerceptionPipeline
    from vlink.runtime.tracking import Candidate

    class Named:
        class_names = ("blue_ball", "red_ball")

    rc = RuntimePerceptionConfig(obstacle_classes=("red_ball",), tracking={"confirm_hits": 2})
    pipe = PerceptionPipeline(Named(), rc, np.random.default_rng(0))

    def see(t: float) -> list[int]:
        c = Candidate(np.array([0.6, 0.1, 0.05]), 0.05, 0.005, "red_ball", 0.9, 0.0)
        pipe.tracker.update(t, [c])
        return [m.track_id for m in pipe.obstacles(t)]

    assert see(0.0) == [] and see(1 / 30) == [0]
    pipe.reset()
    assert pipe.obstacles(0.1) == [] and see(0.2) == [] and see(0.2 + 1 / 30) == [1]
    pipe.restart()
    assert pipe.obstacles(0.3) == [] and see(0.4) == [] and see(0.4 + 1 / 30) == [0]
    assert pipe.tracker.cfg == rc.tracking and pipe.tracker.obstacle_classes == ("red_ball",)
