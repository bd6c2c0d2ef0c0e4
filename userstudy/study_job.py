"""vlink study: the study with people, from setup to figures.

    vlink study setup configs/study/userstudy.yaml --out runs/study trials=4
    vlink study run runs/study --participant P01 --operator human   # or direct, careful
    vlink study analyze runs/study --out runs/study/analysis
    vlink study simulate configs/study/simulated.yaml --out runs/sim --operator human
    vlink study scenes runs/study --participant P01 --condition without --out scenes.yaml
    vlink study import runs/study --participant P01 --condition without --session runs/s1
    vlink study tlx runs/study --participant P01 --condition with --port 8766
    vlink study calibrate --out calibration.json --scenes 40

``setup`` writes STUDY/study.yaml and each participant's plan (counterbalanced condition
order, goals drawn per trial). ``run`` runs (or resumes) one participant's session: the
trials, then the NASA-TLX after each condition; simulated operators take the TLX from the
answer model. ``analyze`` writes STUDY/analysis/ (report.md, analysis.json, Figs. 9-11).
``simulate`` is setup, every session and analyze with simulated participants. ``tlx``
serves the NASA-TLX form for a person (http://127.0.0.1:PORT/, this machine only) and
saves the answer; a closed tab loses nothing until the form is submitted. A person's
trials run in ``vlink teleop``: ``scenes`` writes a condition's planned trials as its
scenes file, ``import`` reads the session's summary.json back (vlink.userstudy.bridge).
``calibrate`` fits the human-operator model to the paper's without-algorithm figures.
Everything stays in STUDY on this machine (docs/userstudy.md).
"""

from __future__ import annotations

import argparse

from vlink.jobs import JobParser, job_parser, print_summary, resolve_config

DEFAULT_CONFIG = "configs/study/userstudy.yaml"
COMMANDS = ("setup", "run", "analyze", "simulate", "scenes", "import", "tlx", "calibrate")


def _headline(result: dict) -> dict[str, object]:
    h: dict[str, object] = {}
    for c, v in result["time"].items():
        m = v["all"]["mean"]
        h[f"time {c}"] = "n/a" if m is None else f"{m:.2f} s"
    for r in result["collisions"]:
        if r["group"] != "all":
            h[f"collisions {r['condition']} {r['group']}"] = f"{r['collided']}/{r['trials']}"
    ch = result.get("change", {})
    for key, name in (("time", "time change"), ("tlx_overall", "NASA-TLX change")):
        rc = ch.get(key, {}).get("relative_change")
        if rc is not None:
            h[name] = f"{100 * rc:+.2f} %"
    return h


def setup(argv: list[str]) -> int:
    from vlink.userstudy.config import UserStudyConfig
    from vlink.userstudy.store import StudyStore

    p = job_parser("study setup", __doc__, DEFAULT_CONFIG)
    p.add_argument("--out", required=True, help="the study folder")
    args = p.parse_args(argv)
    cfg = resolve_config(UserStudyConfig, args)
    store = StudyStore.setup(cfg, args.out)
    print_summary(
        "vlink study setup",
        {"study": store.folder / "study.yaml"},
        {
            "participants": len(cfg.participants),
            "conditions": ", ".join(cfg.conditions),
            "trials per condition": f"{cfg.trials} (+{cfg.practice_trials} practice)",
        },
    )
    return 0


def _operator_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--operator",
        default="human",
        choices=["human", "direct", "careful"],
        help="simulated operator: the human model or a scripted one",
    )


def run(argv: list[str]) -> int:
    from vlink.userstudy.simulated import simulate_sessions
    from vlink.userstudy.store import StudyStore

    p = JobParser(prog="vlink study run", description="run or resume a session")
    p.add_argument("study", help="the study folder (vlink study setup)")
    p.add_argument("--participant", required=True, help="the participant's id")
    _operator_flag(p)
    args = p.parse_args(argv)
    store = StudyStore.open(args.study)
    store.plan(args.participant)  # an unknown participant or a corrupt session, before work
    ran = simulate_sessions(
        store,
        args.operator,
        [args.participant],
        on_trial=lambda r: print(f"  {r.key}: {_trial_line(r)}"),
    )
    print_summary(
        "vlink study run",
        {"participant": store.participant_dir(args.participant)},
        {
            "trials run": ran[args.participant]["trials"],
            "NASA-TLX filled": ran[args.participant]["tlx"],
        },
    )
    return 0


def _trial_line(r) -> str:
    t = "timeout" if r.completion_time_s is None else f"{r.completion_time_s:.1f} s"
    return f"{t}, {'collision' if r.collisions else 'no collision'}"


def analyze(argv: list[str]) -> int:
    from vlink.userstudy.simulated import analyze_folder

    p = JobParser(prog="vlink study analyze", description="the study's figures")
    p.add_argument("study", help="the study folder")
    p.add_argument("--out", help="output folder (default STUDY/analysis)")
    args = p.parse_args(argv)
    res = analyze_folder(args.study, args.out)
    print(res["report"])
    print_summary("vlink study analyze", res["files"], _headline(res["result"]))
    return 0


def simulate(argv: list[str]) -> int:
    from vlink.userstudy.config import UserStudyConfig
    from vlink.userstudy.simulated import analyze_folder, simulate_sessions
    from vlink.userstudy.store import StudyStore

    p = job_parser("study simulate", __doc__, DEFAULT_CONFIG)
    p.add_argument("--out", required=True, help="the study folder")
    _operator_flag(p)
    args = p.parse_args(argv)
    cfg = resolve_config(UserStudyConfig, args)
    store = StudyStore.setup(cfg, args.out)
    simulate_sessions(
        store,
        args.operator,
        on_trial=lambda r: print(f"  {r.participant} {r.key}: {_trial_line(r)}"),
    )
    res = analyze_folder(store.folder)
    print(res["report"])
    print_summary("vlink study simulate", res["files"], _headline(res["result"]))
    return 0


def _person_flags(prog: str, what: str) -> argparse.ArgumentParser:
    p = JobParser(prog=f"vlink study {prog}", description=what)
    p.add_argument("study", help="the study folder")
    p.add_argument("--participant", required=True, help="the participant's id")
    p.add_argument("--condition", required=True, help="the condition")
    return p


def scenes(argv: list[str]) -> int:
    from vlink.userstudy.bridge import write_condition_scenes
    from vlink.userstudy.simulated import teleop_config
    from vlink.userstudy.store import StudyStore

    p = _person_flags("scenes", "a condition's planned trials as a vlink teleop scenes file")
    p.add_argument("--out", required=True, help="the scenes file (YAML)")
    args = p.parse_args(argv)
    store = StudyStore.open(args.study)
    path = write_condition_scenes(
        store, args.participant, args.condition, teleop_config(store.cfg), args.out
    )
    print(path.read_text().splitlines()[1].lstrip("# "))
    print_summary("vlink study scenes", {"scenes": path}, {})
    return 0


def import_(argv: list[str]) -> int:
    from vlink.userstudy.bridge import import_session
    from vlink.userstudy.store import StudyStore

    p = _person_flags("import", "a vlink teleop session's trials into the study")
    p.add_argument(
        "--session", help="vlink teleop's --out (default STUDY/participants/P/teleop/CONDITION)"
    )
    args = p.parse_args(argv)
    store = StudyStore.open(args.study)
    added = import_session(store, args.participant, args.condition, args.session)
    print_summary(
        "vlink study import",
        {"participant": store.participant_dir(args.participant)},
        {"trials added": len(added)},
    )
    return 0


def tlx(argv: list[str]) -> int:
    import numpy as np

    from vlink.errors import ConfigError
    from vlink.userstudy.form import TLXForm
    from vlink.userstudy.store import StudyStore
    from vlink.userstudy.tlx import pair_order

    p = JobParser(prog="vlink study tlx", description="the NASA-TLX form")
    p.add_argument("study", help="the study folder")
    p.add_argument("--participant", required=True, help="the participant's id")
    p.add_argument("--condition", required=True, help="the condition just finished")
    p.add_argument("--port", type=int, default=8766, help="port on 127.0.0.1 (0: any)")
    args = p.parse_args(argv)
    store = StudyStore.open(args.study)
    plan = store.plan(args.participant)
    if args.condition not in plan.order:
        raise ConfigError(
            f"unknown condition {args.condition!r}; this study has: {', '.join(plan.order)}"
        )
    if store.tlx_path(args.participant, args.condition).exists():
        raise ConfigError(
            f"{args.participant} has filled the NASA-TLX of {args.condition!r} "
            "already (delete its file to ask again)"
        )
    k = store.cfg.conditions.index(args.condition)
    order = pair_order(np.random.default_rng([store.cfg.seed, plan.index, 2000 + k]))
    form = TLXForm(
        order,
        lambda a: store.save_tlx(args.participant, args.condition, a),
        f"NASA-TLX: the task you just did ({args.condition} condition)",
        args.port,
    )
    with form:
        print(
            f"vlink study tlx: open {form.url} (Ctrl-C to stop; nothing is saved until "
            "the form is submitted)",
            flush=True,
        )
        form.wait()
    print_summary(
        "vlink study tlx",
        {"answer": store.tlx_path(args.participant, args.condition)},
        {"overall workload": f"{form.answer.overall:.2f}"},
    )
    return 0


def calibrate(argv: list[str]) -> int:
    from vlink.io import write_json
    from vlink.userstudy.calibrate import CalibrationTargets
    from vlink.userstudy.calibrate import calibrate as fit
    from vlink.userstudy.config import HumanModelConfig, UserStudyConfig
    from vlink.userstudy.simulated import teleop_config
    from vlink.userstudy.trials import SimTrialRunner

    p = JobParser(
        prog="vlink study calibrate",
        description="fit the human model to the paper's without figures",
    )
    p.add_argument("--out", required=True, help="the calibration's JSON file")
    p.add_argument("--scenes", type=int, default=40, help="calibration scenes")
    args = p.parse_args(argv)
    targets = CalibrationTargets(scenes=args.scenes)
    base = UserStudyConfig(participants=[{"id": "calibration", "skill": "skilled"}])
    runner = SimTrialRunner(teleop_config(base), HumanModelConfig())

    def one(cfg: HumanModelConfig, spec, skill: str):
        runner.human = cfg
        return runner(spec, "calibration", skill, "human")[0]

    try:
        res = fit(HumanModelConfig(), targets, base.goals, one, log=print)
    finally:
        runner.close()
    write_json(args.out, res)
    f = res["fitted"]
    print_summary(
        "vlink study calibrate",
        {"calibration": args.out},
        {
            "depth_sigma_m": res["depth_sigma_m"],
            "time_scale": f"{res['time_scale']:.3f}",
            "fitted mean time": f"{f['mean_time_s']:.2f} s",
            "fitted collision rates": f["collision_rate"],
        },
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    import sys

    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        return 0 if argv else 2
    cmd, rest = argv[0], argv[1:]
    if cmd not in COMMANDS:
        from vlink.errors import ConfigError

        raise ConfigError(f"unknown study command {cmd!r}; commands: {', '.join(COMMANDS)}")
    return {
        "setup": setup,
        "run": run,
        "analyze": analyze,
        "simulate": simulate,
        "scenes": scenes,
        "import": import_,
        "tlx": tlx,
        "calibrate": calibrate,
    }[cmd](rest)
