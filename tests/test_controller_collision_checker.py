"""The collision checker the safety claims rest on: every link of the arm (and the tool)
placed into a ball is seen as a contact with that link, and the episode's query schedule
(a query only when the arm may have come within reach) misses no collision that a query at
every step finds, on randomised episodes with and without the avoidance."""

from __future__ import annotations

import numpy as np
import pytest

from vlink.controller.kinematics import ArmModel
from vlink.controller.perception import BallState
from vlink.study.config import TeleopConfig
from vlink.study.episode import QUERY_M, SAFETY_M, run_episode
from vlink.study.experiment import episode_rng
from vlink.study.perception import OraclePerception
from vlink.study.scene import draw_scene
from vlink.study.sim import SimWorld

CFG = TeleopConfig(plot=False)
ARM = ArmModel(CFG.arm.tool_offset, tool_radius=CFG.arm.tool_radius_m)


@pytest.fixture(scope="module")
def world():
    w = SimWorld(CFG.arm.tool_offset, CFG.arm.tool_radius_m)
    yield w
    w.close()


def test_each_link_placed_into_a_ball_is_a_contact_of_that_link(world) -> None:
    """A 3 cm ball at the middle of each capsule's axis (inside its link) for every link
    and the tool: the checker reports a negative distance, on that link."""
    q = ARM.solve_ik(np.array(CFG.scene.start), np.diag([-1.0, 1.0, -1.0]))
    _, _, _, oMi, _ = ARM.joint_kinematics(q)
    world.set_q(q)
    seen = []
    for cap in ARM.capsules:
        M = oMi[cap.joint]
        mid = M.rotation @ (0.5 * (cap.a + cap.b)) + M.translation
        world.set_obstacles((BallState(mid, 0.03),))
        dist, link, _ = world.closest(QUERY_M)
        assert dist < 0.0, cap.name
        # pybullet's link index: −1 the base (link 0), j − 1 the link of joint j, 7 the tool
        name = world.link_name(link)
        seen.append(name)
        if cap.name != "lbr_iiwa_link_0":  # the base's mesh sits inside link 1's, too
            assert name in (cap.name, "vlink_tool" if cap.name == "lbr_iiwa_link_7" else None)
    assert "vlink_tool" in seen and len(set(seen)) >= 8


class BruteForce:
    """on_step hook: the exact distance at every control step (a second pybullet client)."""

    def __init__(self, scene) -> None:
        self.w = SimWorld(CFG.arm.tool_offset, CFG.arm.tool_radius_m)
        self.scene = scene
        self.w.set_obstacles(scene.obstacles)
        self.min = np.inf

    def __call__(self, t, q, xdot, res) -> None:
        self.w.set_q(q)
        self.w.move_obstacles(self.scene.obstacles_at(t))
        self.min = min(self.min, self.w.link_distance(QUERY_M)[0])


@pytest.mark.parametrize("avoidance", [True, False])
def test_the_query_schedule_misses_no_collision(world, avoidance) -> None:
    """Six clutter scenes (moving balls among them): the scheduled checker's minimum is an
    upper bound of the brute-force one, any approach within SAFETY_M (5 mm) is seen, and
    both agree on every contact."""
    cfg = TeleopConfig(plot=False, scene={"kind": "clutter"}, episode={"time_limit_s": 6.0})
    n_contact = 0
    for i in range(6):
        scene = draw_scene(cfg, episode_rng(9, i, 0), i, ARM)
        bf = BruteForce(scene)
        try:
            perc = OraclePerception(0.0, 0.0, 30.0, episode_rng(9, i, 2))
            r = run_episode(cfg, scene, "direct", avoidance, perc, "oracle", episode_rng(9, i, 1),
                            world, ARM, on_step=bf)  # fmt: skip
        finally:
            bf.w.close()
        # the queries' minimum bounds the true one from above, and between two queries the
        # arm stays SAFETY_M clear: a closer approach than that is always queried
        assert r.min_link_obstacle_m >= bf.min - 1e-9
        assert bf.min >= min(r.min_link_obstacle_m, SAFETY_M) - 1e-9
        assert r.collided == (bf.min <= 0.0) or (r.collided and bf.min < 0.002)
        n_contact += r.collided
    if not avoidance:
        assert n_contact >= 2  # the case that matters was exercised
    else:
        assert n_contact == 0
