"""The study's markdown report: the tables behind Figs. 9-11, the tests and the models."""

from __future__ import annotations

from vlink.userstudy.analysis import SKILLS
from vlink.userstudy.tlx import SUBSCALES


def _f(x: float | None, fmt: str = ".2f") -> str:
    return "n/a" if x is None else format(x, fmt)


def _ci(s: dict, fmt: str = ".2f") -> str:
    if s["mean"] is None:
        return "n/a"
    ci = "" if s["ci"] is None else f" [{s['ci'][0]:{fmt}}, {s['ci'][1]:{fmt}}]"
    return f"{s['mean']:{fmt}}{ci} (n={s['n']})"


def _p(x: float | None) -> str:
    """A p-value with its relation: ``= 0.0124``, ``< 0.001``, ``n/a``."""
    return "n/a" if x is None else (f"= {x:.3g}" if x >= 1e-3 else "< 0.001")


def _tests(ch: dict) -> str:
    return (
        f"paired t = {_f(ch.get('t'), '.3f')}, p {_p(ch.get('t_p'))}; Wilcoxon W = "
        f"{_f(ch.get('wilcoxon_w'), '.1f')}, p {_p(ch.get('wilcoxon_p'))} "
        f"(n = {ch.get('n', 0)} participants)"
    )


def _model(name: str, m: dict) -> list[str]:
    if "error" in m:
        return [f"- {name}: not fitted ({m['error']})"]
    fixed = ", ".join(f"{k} {v:+.3f} (p {_p(m['fixed_p'][k])})" for k, v in m["fixed"].items())
    lines = [
        f"- {name}: {fixed}; participant variance {m['participant_var']:.3g}, residual "
        f"{m['residual_var']:.3g}; converged: {m['converged']}"
    ]
    if m["warnings"]:
        lines.append(f"  - warnings: {'; '.join(m['warnings'])}")
    for e in m["emm"]:
        lines.append(
            f"  - EMM {e['condition']} / {e['skill']}: {e['mean']:.2f} "
            f"[{e['ci'][0]:.2f}, {e['ci'][1]:.2f}]"
        )
    return lines


def report_markdown(result: dict, models: dict, title: str = "vlink study") -> str:
    """The report of one analysis (:func:`vlink.userstudy.analysis.analyze`)."""
    g = result["groups"]
    L = [
        f"# {title}",
        "",
        f"{result['participants']} participants ({g['skilled']} skilled, {g['non-skilled']} "
        f"non-skilled); conditions: {', '.join(result['conditions'])}.",
        "",
        "## Collisions (Fig. 9b)",
        "",
        "| condition | group | trials | collided | rate | per participant (mean, 95 % CI) "
        "| reached the goal |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in result["collisions"]:
        L.append(
            f"| {r['condition']} | {r['group']} | {r['trials']} | {r['collided']} | "
            f"{_f(r['rate'], '.3f')} | {_ci(r['per_participant'])} | {r['reached']} |"
        )
    L += [
        "",
        "## Completion time (Fig. 10)",
        "",
        "| condition | all | skilled | non-skilled |",
        "|---|---|---|---|",
    ]
    for c, v in result["time"].items():
        L.append(f"| {c} | {_ci(v['all'])} s | {_ci(v['skilled'])} s | {_ci(v['non-skilled'])} s |")
    ch = result.get("change", {})
    if "time" in ch and "relative_change" in ch["time"]:
        t = ch["time"]
        L += [
            "",
            f"Relative change with vs without: **{100 * t['relative_change']:+.2f} %** "
            f"({t['mean_without']:.2f} s → {t['mean_with']:.2f} s; mean of the participants' "
            f"own changes {100 * t['mean_participant_change']:+.2f} %); {_tests(t)}.",
        ]
    L += [
        "",
        "## NASA-TLX (Fig. 11)",
        "",
        "| subscale | " + " | ".join(f"{c} {s}" for c in result["tlx"] for s in SKILLS) + " |",
        "|---|" + "---|" * (len(result["tlx"]) * 2),
    ]
    for s in SUBSCALES:
        L.append(
            f"| {s} | "
            + " | ".join(
                _f(result["tlx"][c]["subscales"][s][k]["mean"], ".1f")
                for c in result["tlx"]
                for k in SKILLS
            )
            + " |"
        )
    L.append(
        "| **overall (weighted)** | "
        + " | ".join(
            _f(result["tlx"][c]["overall"][k]["mean"], ".2f") for c in result["tlx"] for k in SKILLS
        )
        + " |"
    )
    for c, v in result["tlx"].items():
        L.append(f"\nOverall workload {c}: {_ci(v['overall']['all'])}.")
    if "tlx_overall" in ch and "relative_change" in ch["tlx_overall"]:
        t = ch["tlx_overall"]
        L += [
            "",
            f"Relative change of the overall workload: **{100 * t['relative_change']:+.2f} %** "
            f"({t['mean_without']:.2f} → {t['mean_with']:.2f}); {_tests(t)}.",
        ]
    if "collisions" in ch and ch["collisions"].get("n"):
        L += ["", f"Collided trials per participant, without vs with: {_tests(ch['collisions'])}."]
    L += ["", "## Mixed models: condition × skill, participant random intercept", ""]
    for name, key in (
        ("collision count (Fig. 9b)", "collisions"),
        ("completion time per trial (Fig. 10b)", "time"),
        ("NASA-TLX overall (Fig. 11c)", "tlx_overall"),
    ):
        L += _model(name, models[key])
    return "\n".join(L) + "\n"
