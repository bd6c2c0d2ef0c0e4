"""The study's safety rows count what they say on hand-made episodes, and Fig. 9a has a side
view where a ball above the path is drawn above it, with every episode's closest link."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle

from vlink.study.episode import EpisodeResult
from vlink.study.plots import top_view_figure
from vlink.study.safety import safety_markdown, safety_rows


def ep(index, operator, avoidance, success, collided, **kw) -> EpisodeResult:
    base = dict(
        operator=operator, avoidance=avoidance, perception="oracle", seed=0, index=index,
        goal="red_ball", obstacle_radius_m=0.05, success=success, collided=collided,
        completion_time_s=5.0 if success else None, min_tool_obstacle_m=0.2,
        min_link_obstacle_m=-0.01 if collided else 0.05, path_length_m=0.6, active_time_s=1.0,
        peak_force_n=1.0, max_orientation_err_deg=0.1, max_speed_ratio=0.5,
        active_distance_dev_mm=0.1, commands_rejected=0,
        outcome="collision" if collided else ("success" if success else "timeout"),
    )  # fmt: skip
    base.update(kw)
    return EpisodeResult(**base)


def test_safety_rows_count_ways_successes_and_safe_stops() -> None:
    eps = [
        ep(0, "direct", True, True, False), ep(0, "careful", False, True, False),
        ep(1, "direct", True, False, False), ep(1, "careful", False, True, False),
        ep(2, "direct", True, False, False), ep(2, "careful", False, False, True),
        ep(3, "direct", True, True, False), ep(3, "careful", False, False, False),
    ]  # fmt: skip
    (row,) = safety_rows(eps)
    assert row["episodes"] == 4 and row["collisions"] == 0
    # ways: 0 and 1 (the witness), 3 (the controller itself); none known for 2
    assert row["scenes_with_a_way"] == 3 and row["successes_where_a_way_exists"] == 2
    assert (
        row["scenes_the_witness_solved"] == 2 and row["successes_where_the_witness_succeeded"] == 1
    )
    assert row["scenes_without_a_known_way"] == 1 and row["stopped_safely_there"] == 1
    assert "2/3 (66.7 %)" in safety_markdown([row])
    assert safety_rows([e for e in eps if not e.avoidance]) == []


def test_the_side_view_draws_a_ball_above_the_path_above_it() -> None:
    start, goal = [0.4, -0.4, 0.45], [0.5, 0.2, 0.45]
    ball = {"center": [0.45, -0.1, 0.65], "radius": 0.06, "velocity": [0.0, 0.0, 0.0]}
    traj = [[0.1 * k, 0.4 + 0.01 * k, -0.4 + 0.06 * k, 0.45, 0.0] for k in range(11)]
    near = {"closest_link": "lbr_iiwa_link_6", "closest_point_m": [0.45, -0.1, 0.57]}
    e = ep(0, "direct", True, True, False, start_xyz=start, goal_xyz=goal, obstacles=[ball],
           trajectory=traj, **near)  # fmt: skip
    fig = top_view_figure([e], 0.175)
    top, side = fig.axes[:2]
    u = np.subtract(goal[:2], start[:2])
    s_c = float(np.dot(np.subtract(ball["center"][:2], start[:2]), u / np.linalg.norm(u)))
    discs = [(*p.center, p.radius) for p in side.patches if isinstance(p, Circle)]
    np.testing.assert_allclose(discs, [(s_c, 0.65, 0.06), (s_c, 0.65, 0.175)], atol=1e-12)
    z = next(ln.get_ydata() for ln in side.lines if len(ln.get_ydata()) == 11)
    assert np.all(np.asarray(z) < 0.65 - 0.06)  # the path passes under the ball, as drawn
    labels = [t.get_text() for t in top.get_legend().get_texts()]
    assert any("lbr_iiwa_link_6, 50 mm" in t for t in labels)
    plt.close(fig)
