"""Whole-arm protection: the capsules enclose the meshes (vertex by vertex, and against
pybullet's distances), the damper rows are the distances' derivatives (finite differences),
the filter is the identity where it should be and keeps every damper where it acts, and the
seven mechanisms by which balls away from the tool's path got through the arm on a0dbe6a
(each measured there: the figure is in the test's docstring) now end without contact."""

from __future__ import annotations

import numpy as np
import pytest

from vlink.controller.capsules import HULL_MARGIN_M, _mesh_capsules, capsule_excess, read_stl
from vlink.controller.clearance import Balls, clearances, rows
from vlink.controller.config import ControllerConfig
from vlink.controller.kinematics import ArmModel
from vlink.controller.limits import priority_scale
from vlink.controller.protocols import MasterReading
from vlink.controller.whole_arm import WholeArmFilter
from vlink.errors import ConfigError
from vlink.study.config import TeleopConfig
from vlink.study.episode import run_episode
from vlink.study.experiment import Condition, run_conditions
from vlink.study.perception import OraclePerception
from vlink.study.scene import COLUMN, R_TOOL_DOWN, custom_scene
from vlink.study.sim import SimWorld

CFG = TeleopConfig(plot=False)
ARM = ArmModel(CFG.arm.tool_offset, tool_radius=CFG.arm.tool_radius_m)
START = np.array(CFG.scene.start)
GOAL = np.array(CFG.scene.goals["red_ball"])
DT = 1.0 / 500


@pytest.fixture(scope="module")
def world():
    w = SimWorld(CFG.arm.tool_offset, CFG.arm.tool_radius_m)
    yield w
    w.close()


class Still:
    """A master held still: the operator commands nothing."""

    peak_force = 0.0
    connected = True

    def connect(self) -> None: ...

    def close(self) -> None: ...

    def observe(self, t, p) -> None:
        pass

    def read_twist(self, t):
        return np.zeros(6)

    def read(self, t) -> MasterReading:
        return MasterReading(self.read_twist(t))

    def apply_force(self, f) -> None:
        self.peak_force = max(self.peak_force, float(np.linalg.norm(f)))


def episode(world, scene, cfg=CFG, operator="direct", master=None, delay=0.0, avoidance=True):
    perc = OraclePerception(0.0, delay, 30.0, np.random.default_rng(1))
    return run_episode(cfg, scene, operator, avoidance, perc, "oracle", np.random.default_rng(0),
                       world, ARM, master=master)  # fmt: skip


def balls_of(centers, radii, velocities=None) -> Balls:
    c = np.atleast_2d(np.asarray(centers, dtype=np.float64))
    v = np.zeros_like(c) if velocities is None else np.atleast_2d(velocities)
    return Balls(c, np.asarray(radii, dtype=np.float64), v, np.zeros(len(c)))


# -- geometry -----------------------------------------------------------------------------
def test_every_capsule_holds_its_mesh_vertex_by_vertex() -> None:
    import pinocchio as pin

    urdf = str(ARM.urdf_path)
    geom = pin.buildGeomFromUrdf(
        ARM.model, urdf, pin.COLLISION, package_dirs=[str(ARM.urdf_path.parent)]
    )
    caps = _mesh_capsules(urdf)
    assert len(caps) == len(geom.geometryObjects) == 8
    for obj, cap in zip(geom.geometryObjects, caps, strict=True):
        V = read_stl(obj.meshPath) @ obj.placement.rotation.T + obj.placement.translation
        excess = capsule_excess(V, cap.a, cap.b, cap.radius - HULL_MARGIN_M)
        assert excess <= 0.0
        assert excess > -1e-4  # and tight: some vertex lies on the fit's surface


def test_capsule_clearance_never_exceeds_pybullets_distance(world) -> None:
    """At random poses and balls round the arm, the capsules' least clearance is at most the
    exact one pybullet measures on the links' collision shapes (and within 4 cm of it)."""
    rng = np.random.default_rng(0)
    gaps = []
    for _ in range(60):
        q = rng.uniform(0.8 * ARM.q_min, 0.8 * ARM.q_max)
        _, _, _, oMi, _ = ARM.joint_kinematics(q)
        link = rng.integers(1, 8)
        c = oMi[link].translation + rng.normal(0, 0.12, 3)
        r = float(rng.uniform(0.03, 0.08))
        world.set_q(q)
        from vlink.controller.perception import BallState

        world.set_obstacles((BallState(c, r),))
        exact, _ = world.link_distance(0.5)
        mine = float(clearances(ARM.capsules, oMi, balls_of(c, [r])).distance.min())
        if exact < 0.5:
            assert mine <= exact + 1e-6
            gaps.append(exact - mine)
    assert len(gaps) > 30 and np.median(gaps) < 0.04


def test_the_column_holds_links_0_and_1_in_any_turn() -> None:
    a, b, rho = COLUMN
    for q1 in np.linspace(ARM.q_min[0], ARM.q_max[0], 13):
        q = np.zeros(7)
        q[0] = q1
        _, _, _, oMi, _ = ARM.joint_kinematics(q)
        for cap in ARM.capsules[:2]:
            for end in (cap.a, cap.b):
                pt = oMi[cap.joint].rotation @ end + oMi[cap.joint].translation
                assert np.hypot(pt[0], pt[1]) + cap.radius <= rho + 1e-9
                assert a[2] - cap.radius - 1e-9 <= pt[2] <= b[2] + 1e-9


def test_damper_rows_are_the_clearances_derivatives() -> None:
    """ḋ = a q̇ − n·v_b against central differences of the clearance itself."""
    rng = np.random.default_rng(3)
    n_checked = 0
    for _ in range(30):
        q = rng.uniform(0.7 * ARM.q_min, 0.7 * ARM.q_max)
        _, _, _, oMi, Jj = ARM.joint_kinematics(q)
        k = int(rng.integers(0, len(ARM.capsules)))
        cap = ARM.capsules[k]
        mid = oMi[cap.joint].rotation @ (0.5 * (cap.a + cap.b)) + oMi[cap.joint].translation
        c = mid + rng.normal(0, 0.1, 3)
        v_b = rng.normal(0, 0.1, 3)
        balls = balls_of(c, [0.05], v_b)
        cl = clearances(ARM.capsules, oMi, balls)
        a, nv = rows(ARM.capsules, oMi, Jj, cl, np.array([[k, 0]]), balls)
        qd = rng.normal(0, 0.3, 7)
        eps = 1e-6

        def dist(s: float, q=q, qd=qd, c=c, v_b=v_b, k=k) -> float:
            _, _, _, o, _ = ARM.joint_kinematics(q + s * qd)
            balls = balls_of(c + s * v_b, [0.05])
            return float(clearances(ARM.capsules, o, balls).distance[k, 0])

        fd = (dist(eps) - dist(-eps)) / (2 * eps)
        np.testing.assert_allclose(a[0] @ qd - nv[0], fd, rtol=1e-5, atol=1e-7)
        n_checked += 1
    assert n_checked == 30


# -- the filter ---------------------------------------------------------------------------
def test_the_filter_is_the_identity_far_from_balls_and_keeps_every_damper_near_them() -> None:
    wa = ControllerConfig().whole_arm
    filt = WholeArmFilter(ARM, wa, np.deg2rad(2.0))
    rng = np.random.default_rng(5)
    q = ARM.solve_ik(START, R_TOOL_DOWN)
    _, _, J, oMi, Jj = ARM.joint_kinematics(q)
    far = balls_of([2.0, 2.0, 2.0], [0.05])
    qd = rng.normal(0, 0.3, 7)
    res = filt(q, qd, J, oMi, Jj, far, DT)
    assert res.qdot is qd and not res.binding
    acted = 0
    for _ in range(40):
        p_link = oMi[int(rng.integers(3, 8))].translation
        balls = balls_of(p_link + rng.normal(0, 0.08, 3), [0.05], rng.normal(0, 0.1, 3))
        qd = rng.normal(0, 0.5, 7)
        res = filt(q, qd, J, oMi, Jj, balls, DT)
        cl = clearances(ARM.capsules, oMi, balls)
        near = np.argwhere(cl.distance < wa.influence_m)
        if not len(near) or res.relaxed:
            continue
        a, nv = rows(ARM.capsules, oMi, Jj, cl, near, balls)
        d = cl.distance[near[:, 0], near[:, 1]]
        floor = -wa.approach_speed * (d - wa.margin_m) / (wa.influence_m - wa.margin_m)
        assert np.all(a @ res.qdot - nv >= floor - 1e-7)
        assert np.all(np.abs(res.qdot) <= ARM.qd_max + 1e-9)
        acted += res.binding
    assert acted > 10


def test_priority_scale_slows_only_the_operators_part() -> None:
    L = np.array([1.0, 1.0, 1.0])
    a, b = np.array([0.6, -0.2, 0.0]), np.array([1.0, 0.5, -2.0])
    out, s = priority_scale(a, b, L)
    np.testing.assert_allclose(out, a + s * b)
    assert np.all(np.abs(out) <= L + 1e-12) and s == pytest.approx(0.4)
    out, s = priority_scale(a, 0.1 * b, L)
    assert s == 1.0 and np.allclose(out, a + 0.1 * b)


# -- the seven mechanisms -----------------------------------------------------------------
def test_1_a_ball_above_the_tools_path_touches_no_link() -> None:
    """The issue's command: r = 6 cm straight above the path, 1.4-3.3 radii up; on a0dbe6a
    2 of 6 collided (link 6 9.7 cm into the ball, the tool at 0.175 m)."""
    cfg = TeleopConfig(plot=False, scene={"obstacle_radius_m": (0.06, 0.06),
                                          "obstacle_lateral": (0.0, 0.0),
                                          "obstacle_vertical": (1.4, 3.3)})  # fmt: skip
    runs = run_conditions(cfg, [Condition("direct", True)], episodes=6, seed=0, workers=1,
                          record_first=0)  # fmt: skip
    assert not any(r.collided for r in runs)
    assert min(r.min_link_obstacle_m for r in runs) > 0.0
    assert sum(r.success for r in runs) >= 5


@pytest.mark.parametrize("h", [0.18, 0.24])
def test_1_custom_heights_above_the_path(world, h) -> None:
    """a0dbe6a: −10.6 cm (h = 0.18) and −11.2 cm (h = 0.24), links 5-7."""
    sc = custom_scene(START, GOAL, [(START + 0.5 * (GOAL - START) + [0, 0, h], 0.06)])
    r = episode(world, sc)
    assert not r.collided and r.success and r.min_link_obstacle_m > 0.01


def test_2_the_bias_goes_where_the_arm_has_room(world) -> None:
    """A ball on the path and one above it that is clear on its own: the fixed "up" bias
    lifted the wrist into the upper ball on a0dbe6a (3 of 4 collided)."""
    hit = 0
    for k, goal in enumerate(CFG.scene.goals.values()):
        goal = np.asarray(goal)
        mid = START + 0.5 * (goal - START)
        sc = custom_scene(
            START, goal, [(mid, 0.05), (mid + np.array([0, 0, 0.26 + 0.02 * k]), 0.06)]
        )
        r = episode(world, sc)
        hit += r.collided
        assert r.min_link_obstacle_m > 0.0
    assert hit == 0


def test_3_two_balls_in_a_row_are_got_round_without_a_stall(world) -> None:
    """12 cm apart on the path: both chains held the tool on the spheres' circle, whose axis
    the goal lies on; on a0dbe6a the direct operator took 18.4 s (the careful one 6.3 s)."""
    u = (GOAL - START) / np.linalg.norm(GOAL - START)
    c1 = START + 0.45 * (GOAL - START)
    sc = custom_scene(START, GOAL, [(c1, 0.05), (c1 + 0.12 * u, 0.05)])
    r = episode(world, sc)
    assert r.success and not r.collided and r.completion_time_s < 9.0


def test_4_working_higher_keeps_link_4_off_the_ball() -> None:
    """Start and goals 15 cm higher (z = 0.60): joint 6 locked at its range, the tool slid
    round the far side and link 4 swept through the ball on a0dbe6a (1 of 10)."""
    goals = {k: (v[0], v[1], 0.60) for k, v in CFG.scene.goals.items()}
    cfg = TeleopConfig(plot=False, scene={"start": (0.41, -0.41, 0.60), "goals": goals})
    runs = run_conditions(cfg, [Condition("direct", True)], episodes=10, seed=0, workers=1,
                          record_first=0)  # fmt: skip
    assert not any(r.collided for r in runs)


@pytest.mark.parametrize("direction, start_m", [((0, 1, 0), 0.35), ((1, 0, 0), 0.35),
                                                ((0, 0, 1), 0.55)])  # fmt: skip
def test_5_a_ball_coming_at_a_still_arm_under_late_perception(world, direction, start_m) -> None:
    """0.1 m/s at a still tool, estimates 0.3 s late (older than stale_after_s, so on
    a0dbe6a they lost their velocity, were not extrapolated and never activated the chain:
    −6 cm from the side and from the front). From above, the arm (not the tool) is what the
    ball meets first (on a0dbe6a −12.5 cm from 0.35 m above, even without the delay; it
    starts 0.55 m up here, so that the first estimate, 0.3 s late, comes before contact)."""
    dd = np.asarray(direction, dtype=np.float64)
    sc = custom_scene(START, GOAL, [(START + start_m * dd, 0.06)], [-0.1 * dd])
    cfg = TeleopConfig(plot=False, episode={"time_limit_s": 6.0})
    r = episode(world, sc, cfg, master=Still(), delay=0.3)
    assert not r.collided and r.min_link_obstacle_m > 0.0


def test_5_stale_policy_stop_lets_the_arm_get_out_of_the_way(world) -> None:
    """``stale_policy: stop`` froze the arm in a moving ball's path on a0dbe6a."""
    sc = custom_scene(
        START, GOAL, [(START + np.array([0, 0.35, 0]), 0.06)], [np.array([0, -0.1, 0])]
    )
    cfg = TeleopConfig(plot=False, episode={"time_limit_s": 6.0},
                       controller={"stale_policy": "stop"})  # fmt: skip
    r = episode(world, sc, cfg, master=Still(), delay=0.3)
    assert not r.collided


def test_6_a_fast_ball_keeps_the_tool_off_under_speed_limits(world) -> None:
    """A ball at 0.35 m/s pushing the arm outward while the operator pushes in: the whole
    command was scaled, avoidance included, and the tool fell inside d on a0dbe6a."""
    u = (GOAL - START) / np.linalg.norm(GOAL - START)
    sc = custom_scene(START, GOAL, [(START + 0.45 * u, 0.06)], [-0.35 * u])
    cfg = TeleopConfig(plot=False, episode={"time_limit_s": 3.0})
    r = episode(world, sc, cfg)
    assert not r.collided and r.min_link_obstacle_m > 0.0


def test_7_a_threshold_inside_the_margin_is_refused_and_the_tool_body_is_kept_off(world) -> None:
    """d = 0.11 with an 8 cm ball was accepted on a0dbe6a (0.11 > 0.08 + 0.025) and a ball
    4-6 cm above the path collided 4 of 4; now d must also clear the protection's margin, and
    at d = 0.13 the tool's body stays off the ball."""
    with pytest.raises(ValueError, match=r"whole_arm\.margin_m"):
        TeleopConfig(controller={"threshold_m": 0.11}, scene={"obstacle_radius_m": (0.08, 0.08)})
    cfg = TeleopConfig(plot=False, controller={"threshold_m": 0.13},
                       scene={"obstacle_radius_m": (0.08, 0.08)})  # fmt: skip
    for h in (0.04, 0.05, 0.06):
        sc = custom_scene(START, GOAL, [(START + 0.5 * (GOAL - START) + [0, 0, h], 0.08)])
        r = episode(world, sc, cfg)
        assert not r.collided


def test_7_a_sampled_scene_range_that_puts_a_link_in_the_ball_is_refused() -> None:
    from vlink.study.study import check_reachable

    cfg = TeleopConfig(scene={"obstacle_along": (0.0, 0.1), "obstacle_lateral": (-0.6, 0.6),
                              "obstacle_vertical": (2.0, 3.0)})  # fmt: skip
    with pytest.raises(ConfigError, match="can touch"):
        check_reachable(cfg)


# -- what an adversarial review found (each collided before its fix) ----------------------
class Pushing(Still):
    """A master pushing the tool at a constant velocity."""

    def __init__(self, v) -> None:
        self.v = np.r_[np.asarray(v, dtype=np.float64), 0.0, 0.0, 0.0]

    def read_twist(self, t):
        return self.v.copy()


class Tracker:
    """A perception that follows the documented contract: the true still ball at 30 Hz with a
    velocity error; from ``t_occ`` on the ball is hidden and its last estimate is reported
    again with its old stamp; between ``glitch`` (t0, t1) its centre comes as NaN."""

    delivered = True

    def __init__(self, v_err=(0.0, 0.0, 0.0), t_occ=np.inf, glitch=(np.inf, np.inf)) -> None:
        self.v_err, self.t_occ, self.glitch = np.asarray(v_err, dtype=np.float64), t_occ, glitch
        self.reset()

    def reset(self) -> None:
        self.last, self.next = [], 0.0

    def estimates(self, t, world):
        from vlink.controller.perception import ObstacleEstimate

        if t < self.t_occ and t >= self.next - 1e-12:
            self.next += 1 / 30
            self.last = [ObstacleEstimate(b.center_world.copy(), b.radius, t, 0.003,
                                          b.velocity + self.v_err, i)
                         for i, b in enumerate(world.obstacles)]  # fmt: skip
        if self.glitch[0] <= t < self.glitch[1]:
            return [ObstacleEstimate(np.full(3, np.nan), e.radius, e.stamp_s, e.sigma_m,
                                     e.velocity, e.track_id) for e in self.last]  # fmt: skip
        return self.last


def test_the_arm_holds_still_until_the_perception_has_reported(world) -> None:
    """Estimates 0.3 s late and an operator pushing up at 0.5 m/s into a ball 7.6 cm above
    the wrist: the empty list before the first report was taken for free space (link 6
    5.4 cm into the ball)."""
    sc = custom_scene(START, GOAL, [(START + np.array([0.0, 0.0, 0.456]), 0.06)])
    cfg = TeleopConfig(plot=False, episode={"time_limit_s": 2.0})
    r = episode(world, sc, cfg, master=Pushing([0.0, 0.0, 0.5]), delay=0.3)
    assert not r.collided and r.min_link_obstacle_m > 0.0


@pytest.mark.parametrize("policy", ["hold", "stop"])
@pytest.mark.parametrize("v_err", [(0.05, 0.0, 0.0), (0.0, -0.05, 0.0), (0.0, 0.0, 0.03)])
def test_a_hidden_ball_is_not_extrapolated_away_from_where_it_is(world, policy, v_err) -> None:
    """A still ball above the path, hidden from 0.5 s on, its tracker's velocity a few cm/s
    off: extrapolated without end, the believed ball left the real one (link 6 up to 6.1 cm
    into it)."""
    mid = START + 0.5 * (GOAL - START)
    sc = custom_scene(START, GOAL, [(mid + np.array([0.0, 0.0, 0.26]), 0.06)])
    cfg = TeleopConfig(plot=False, controller={"stale_policy": policy},
                       episode={"time_limit_s": 12.0})  # fmt: skip
    r = run_episode(cfg, sc, "direct", True, Tracker(v_err, t_occ=0.5), "tracker",
                    np.random.default_rng(0), world, ARM)  # fmt: skip
    assert not r.collided and r.min_link_obstacle_m > 0.0


def test_a_garbled_estimate_keeps_the_last_good_one(world) -> None:
    """The protection holds link 6 off a ball above the wrist against an upward push; 0.3 s
    of NaN centres had made the ball vanish (link 5 1.7 cm into it)."""
    sc = custom_scene(START, GOAL, [(START + np.array([0.0, 0.0, 0.456]), 0.06)])
    cfg = TeleopConfig(plot=False, episode={"time_limit_s": 4.0})
    up = Pushing([0.0, 0.0, 0.3])
    r = run_episode(cfg, sc, "direct", True, Tracker(glitch=(3.0, 3.3)), "tracker",
                    np.random.default_rng(0), world, ARM, master=up)  # fmt: skip
    assert not r.collided and r.min_link_obstacle_m > 0.0


def test_stale_policy_stop_lets_the_operator_back_away() -> None:
    """Every estimate stale (0.3 s late): the arm froze near the ball and refused backing out
    (0.000 m in 2 s); a command away from every stale ball is now followed."""
    from vlink.controller.perception import ObstacleEstimate
    from vlink.controller.shared import SharedController

    q = ARM.solve_ik(START, R_TOOL_DOWN)
    ctl = SharedController(ARM, ControllerConfig(stale_policy="stop"))
    ctl.reset(q, R_TOOL_DOWN)
    c = START + np.array([0.0, 0.2, 0.0])
    ests = [ObstacleEstimate(c, 0.06, 0.0)]
    into = ctl.step(q, np.array([0.0, 0.1, 0.0]), 1.0, ests, DT)
    away = ctl.step(q, np.array([0.0, -0.1, 0.0]), 1.0, ests, DT)
    assert into.mode == away.mode == "stopped"
    assert not into.qdot.any()
    np.testing.assert_allclose(away.J[:3] @ away.qdot, [0.0, -0.1, 0.0], atol=2e-3)


def test_a_command_whose_norm_overflows_is_rejected() -> None:
    from vlink.controller.shaping import sanitize_command

    for x in ([1e200, 1e200, 0.0], [2e6, 0.0, 0.0]):
        v, status = sanitize_command(np.array(x), 0.5)
        assert status == "rejected" and not v.any()
    v, status = sanitize_command(np.array([73.0, 0.0, 0.0]), 0.5)
    assert status == "clipped" and v[0] == pytest.approx(0.5)


def test_clutter_scenes_keep_what_the_sampler_promises() -> None:
    """Drawn scenes: reachable start and goal, 1-4 balls, none whose threshold sphere holds
    the start or goal, none within its clearance (plus speed x blind_s) of a link at the
    start, no moving one that runs into the arm's fixed column; and every placement drawn."""
    from vlink.study.experiment import episode_rng
    from vlink.study.scene import _hits_column, draw_scene, start_clearance

    cfg = TeleopConfig(scene={"kind": "clutter"})
    c, d = cfg.scene.clutter, cfg.controller.threshold_m
    n_moving, heights = 0, []
    for i in range(40):
        sc = draw_scene(cfg, episode_rng(0, i, 0), i, ARM)
        q0 = ARM.solve_ik(sc.start, R_TOOL_DOWN)
        ARM.solve_ik(sc.goal, R_TOOL_DOWN, q0=q0)
        assert 1 <= len(sc.obstacles) <= 4
        heights += [sc.start[2], sc.goal[2]]
        for b in sc.obstacles:
            speed = float(np.linalg.norm(b.velocity))
            assert np.linalg.norm(b.center_world - sc.start) > d
            assert np.linalg.norm(b.center_world - sc.goal) > d
            assert start_clearance(ARM, q0, (b,)) >= c.start_clearance_m + speed * c.blind_s
            assert speed <= c.speed_mps[1] + 1e-12
            if speed:
                n_moving += 1
                assert not _hits_column(b, cfg.episode.time_limit_s)
    assert n_moving > 5 and min(heights) < 0.35 and max(heights) > 0.55
