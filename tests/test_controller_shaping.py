"""The command shaping near an obstacle (controller/shaping.py), function by function.

The closed-loop tests (test_controller_shared.py) see these only through whole episodes;
here each one is checked against its definition in the module docstring.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vlink.controller.shaping import guard_elevation, sanitize_command, tangential_bias

BALL = np.array([0.6, 0.0, 0.5])
MIN_ELEV = math.radians(-15.0)


def _tool_at(elev_deg: float, azimuth_deg: float = 0.0, d: float = 0.2) -> np.ndarray:
    """The tool at distance d from the ball centre, at this elevation [deg] seen from it."""
    el, az = math.radians(elev_deg), math.radians(azimuth_deg)
    return BALL + d * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az),
                                math.sin(el)])  # fmt: skip


def _down_tangent(p: np.ndarray) -> np.ndarray:
    e = (p - BALL) / np.linalg.norm(p - BALL)
    down = np.array([0.0, 0.0, -1.0]) + e[2] * e
    return down / np.linalg.norm(down)


@pytest.mark.parametrize("elev", [-20.0, -40.0, -70.0])
def test_below_the_limit_the_downward_tangential_part_goes(elev: float) -> None:
    p = _tool_at(elev, azimuth_deg=30.0)
    down = _down_tangent(p)
    e = (p - BALL) / np.linalg.norm(p - BALL)
    side = np.cross(e, down)
    v = 0.07 * down + 0.03 * side - 0.02 * e  # lower, sideways and inward
    out = guard_elevation(v, p, BALL, MIN_ELEV)
    assert out @ down == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(out, v - (v @ down) * down, atol=1e-12)
    # what does not take the tool lower is kept: the sideways and radial parts
    assert out @ side == pytest.approx(0.03) and out @ e == pytest.approx(-0.02)


@pytest.mark.parametrize("elev", [-20.0, -60.0])
def test_below_the_limit_upward_and_outward_commands_pass(elev: float) -> None:
    p = _tool_at(elev)
    up = -_down_tangent(p)
    e = (p - BALL) / np.linalg.norm(p - BALL)
    for v in (0.05 * up, 0.04 * e, 0.03 * up + 0.02 * e):
        np.testing.assert_array_equal(guard_elevation(v, p, BALL, MIN_ELEV), v)


@pytest.mark.parametrize("elev", [-10.0, 0.0, 45.0])
def test_above_the_limit_nothing_changes(elev: float) -> None:
    p = _tool_at(elev)
    v = 0.08 * _down_tangent(p)  # straight down the sphere
    np.testing.assert_array_equal(guard_elevation(v, p, BALL, MIN_ELEV), v)


def test_the_guard_switched_off_and_degenerate_places() -> None:
    p = _tool_at(-50.0)
    v = 0.08 * _down_tangent(p)
    np.testing.assert_array_equal(guard_elevation(v, p, BALL, -math.pi / 2), v)  # off
    np.testing.assert_array_equal(guard_elevation(v, BALL.copy(), BALL, MIN_ELEV), v)
    # straight under the ball the tangent plane is horizontal: there is no "lower" in it
    under = BALL + np.array([0.0, 0.0, -0.2])
    np.testing.assert_array_equal(guard_elevation(v, under, BALL, MIN_ELEV), v)


def test_sliding_round_the_ball_stops_at_the_limit() -> None:
    """Integrate a command that slides the tool down the sphere's surface: the guard holds
    the elevation at the limit (to the step's first-order error), where it would go on
    under the ball without it."""
    p = _tool_at(0.0, azimuth_deg=-20.0)
    d, dt = 0.2, 0.01
    for _ in range(400):
        v = 0.1 * _down_tangent(p)
        p = p + guard_elevation(v, p, BALL, MIN_ELEV) * dt
        p = BALL + d * (p - BALL) / np.linalg.norm(p - BALL)  # keep it on the sphere
    elev = math.asin((p - BALL)[2] / d)
    assert math.degrees(elev) == pytest.approx(-15.0, abs=0.5)


def test_tangential_bias_against_the_head_on_deadlock() -> None:
    """b = (β v_r − |v_t|) t̂, t̂ the preferred direction on the tangent plane: afterwards
    the tangential speed is exactly β v_r."""
    p = BALL + np.array([-0.2, 0.0, 0.0])
    u = (BALL - p) / 0.2
    up = np.array([0.0, 0.0, 1.0])
    beta = 0.5
    v = 0.1 * u + 0.01 * np.array([0.0, 1.0, 0.0])  # nearly straight at the centre
    b = tangential_bias(v, p, BALL, beta, up)
    assert b @ u == pytest.approx(0.0, abs=1e-12)  # on the tangent plane
    assert b / np.linalg.norm(b) == pytest.approx(up)  # towards the preferred side
    w = v + b
    v_t = w - (w @ u) * u
    assert v_t @ up == pytest.approx(beta * 0.1 - 0.01)  # β v_r − |v_t| along t̂
    # enough tangential speed already, moving away, or β = 0: no bias
    assert not tangential_bias(0.1 * u + 0.06 * up, p, BALL, beta, up).any()
    assert not tangential_bias(-0.1 * u, p, BALL, beta, up).any()
    assert not tangential_bias(v, p, BALL, 0.0, up).any()


def test_tangential_bias_when_the_preferred_direction_is_along_the_ray() -> None:
    p = BALL + np.array([0.0, 0.0, 0.2])  # above: up is along the ray
    u = np.array([0.0, 0.0, -1.0])
    b = tangential_bias(0.1 * u, p, BALL, 0.5, np.array([0.0, 0.0, 1.0]))
    assert b @ u == pytest.approx(0.0, abs=1e-12)
    assert np.linalg.norm(b) == pytest.approx(0.05)


def test_sanitize_command() -> None:
    v, status = sanitize_command(np.array([0.3, 0.4, 0.0, 1.0, 2.0, 3.0]), 0.25)
    assert status == "clipped"
    np.testing.assert_allclose(v, [0.15, 0.2, 0.0])  # direction kept, speed at the limit
    v, status = sanitize_command(np.array([0.01, 0.0, 0.02]), 0.25)
    assert status == "ok" and v.tolist() == [0.01, 0.0, 0.02]
    v, status = sanitize_command(np.array([np.nan, 0.0, 0.0]), 0.25)
    assert status == "rejected" and not v.any()
