"""The safety claim of a study, per condition with the avoidance: contact, success where a way
exists, and how the other scenes end.

A scene *has a way* when some driver reached its goal without any link touching a ball: the
careful operator without the avoidance (a witness independent of the controller), or an
operator with it. Success is then counted over the scenes that have a way; every other
scene must end *stopped safely*: the time limit reached with no contact. A scene no driver
solved may still have a way that none found, so the rate over the scenes with a way is an
upper bound on what a perfect witness would give; the rate over the scenes the independent
witness alone solved is reported beside it.
"""

from __future__ import annotations

from collections.abc import Sequence

from vlink.study.episode import EpisodeResult


def has_way(episodes: Sequence[EpisodeResult]) -> dict[int, bool]:
    """Scene index -> whether some episode on it reached the goal without contact."""
    out: dict[int, bool] = {}
    for e in episodes:
        out[e.index] = out.get(e.index, False) or (e.success and not e.collided)
    return out


def safety_rows(episodes: Sequence[EpisodeResult]) -> list[dict]:
    """One row per condition with the avoidance (module docstring); [] when none ran."""
    way = has_way(episodes)
    witness = any(e.operator == "careful" and not e.avoidance for e in episodes)
    solo = has_way([e for e in episodes if e.operator == "careful" and not e.avoidance])
    rows = []
    for op in dict.fromkeys(e.operator for e in episodes if e.avoidance):
        rs = [e for e in episodes if e.avoidance and e.operator == op]
        with_way = [e for e in rs if way[e.index]]
        other = [e for e in rs if not way[e.index]]
        rows.append({
            "condition": f"{op}/with avoidance", "episodes": len(rs),
            "collisions": sum(e.collided for e in rs),
            "scenes_with_a_way": len(with_way),
            "successes_where_a_way_exists": sum(e.success for e in with_way),
            "success_rate_where_a_way_exists": (
                sum(e.success for e in with_way) / len(with_way) if with_way else None),
            "scenes_the_witness_solved": sum(solo.get(e.index, False) for e in rs),
            "successes_where_the_witness_succeeded": sum(
                e.success for e in rs if solo.get(e.index, False)),
            "scenes_without_a_known_way": len(other),
            "stopped_safely_there": sum(not e.collided for e in other),
            "witness": "careful without avoidance, or any driver" if witness else "any driver",
            "closest_links": _count(e.closest_link for e in rs if e.min_link_obstacle_m < 0.02),
        })  # fmt: skip
    return rows


def _count(names) -> dict[str, int]:
    out: dict[str, int] = {}
    for n in names:
        out[str(n)] = out.get(str(n), 0) + 1
    return dict(sorted(out.items()))


def safety_markdown(rows: list[dict]) -> str:
    """The rows as a Markdown table (empty string for none)."""
    if not rows:
        return ""
    lines = ["", "Whole-arm safety (a scene has a way when some driver reached its goal without "
             "contact; the careful operator without the avoidance is the independent witness):",
             "", "| condition | episodes | collisions | success where a way exists | "
             "success where the careful operator without it succeeded | "
             "no known way: stopped safely |", "|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        rate = r["success_rate_where_a_way_exists"]
        rs = "n/a" if rate is None else f"{100 * rate:.1f} %"
        lines.append(
            f"| {r['condition']} | {r['episodes']} | {r['collisions']} | "
            f"{r['successes_where_a_way_exists']}/{r['scenes_with_a_way']} ({rs}) | "
            f"{r['successes_where_the_witness_succeeded']}/{r['scenes_the_witness_solved']} | "
            f"{r['stopped_safely_there']}/{r['scenes_without_a_known_way']} |"
        )
    return "\n".join(lines) + "\n"
