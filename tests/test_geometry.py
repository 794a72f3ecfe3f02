"""The shared geometry: quaternions and matrices agree both ways, frames invert, the grasp-frame convention and
the objects' extents."""

from __future__ import annotations

import math

import numpy as np

from scenarios.schema import ObjectSpec
from world.geometry import (
    approach_axis,
    closing_axis,
    flipped,
    from_frame,
    half_height,
    matrix_to_quat,
    quat_to_matrix,
    tilt_deg,
    to_frame,
    width_along,
    yaw_quaternion,
    yawed,
)


def _spec(shape: str, size: tuple[float, float, float]) -> ObjectSpec:
    return ObjectSpec(shape=shape, size=size, mass=0.1, start=(0.0, 0.0), goal=(0.1, 0.1))


def test_a_quaternion_survives_the_round_trip_through_its_matrix() -> None:
    rng = np.random.default_rng(3)
    for q in rng.standard_normal((200, 4)):
        q /= np.linalg.norm(q)
        r = quat_to_matrix(q)
        assert np.allclose(r @ r.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(r), 1.0)
        back = np.asarray(matrix_to_quat(r))
        assert back[3] >= 0 and np.allclose(back, q if q[3] >= 0 else -q, atol=1e-9)


def test_a_quaternion_need_not_be_of_unit_length() -> None:
    q = np.array([0.1, -0.4, 0.3, 0.8])
    assert np.allclose(quat_to_matrix(3.0 * q), quat_to_matrix(q / np.linalg.norm(q)), atol=1e-12)


def test_frames_invert_and_move_points_as_the_rotation_says() -> None:
    pts = np.random.default_rng(1).uniform(-1, 1, (50, 3))
    pos, orn = (0.3, -0.2, 0.7), yaw_quaternion(90.0)
    assert np.allclose(from_frame(to_frame(pts, pos, orn), pos, orn), pts)
    assert np.allclose(to_frame(np.array([[0.3, 0.8, 0.7]]), pos, orn), [[1.0, 0.0, 0.0]])


def test_a_flipped_grasp_keeps_its_approach_and_reverses_its_closing_axis() -> None:
    q = matrix_to_quat(np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]))
    f = flipped(q)
    assert np.allclose(approach_axis(f), approach_axis(q)) and np.allclose(approach_axis(q), [0, 0, -1])
    assert np.allclose(closing_axis(f), -closing_axis(q))


def test_yaw_turns_about_the_vertical_and_tilts_nothing() -> None:
    q = yawed(yaw_quaternion(30.0), math.radians(60.0))
    assert np.allclose(quat_to_matrix(q), quat_to_matrix(yaw_quaternion(90.0)), atol=1e-12)
    assert tilt_deg(q) < 1e-6
    assert math.isclose(tilt_deg((math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4))), 90.0)


def test_half_height_and_width_follow_the_shape() -> None:
    box, ball = _spec("box", (0.1, 0.04, 0.2)), _spec("sphere", (0.07, 0.07, 0.07))
    assert half_height(box) == 0.1 and half_height(ball) == 0.035
    upright = (0.0, 0.0, 0.0, 1.0)
    assert math.isclose(width_along(box, upright, (0.0, 1.0, 0.0)), 0.04)
    assert math.isclose(width_along(box, yaw_quaternion(90.0), (0.0, 1.0, 0.0)), 0.1)
    assert math.isclose(width_along(ball, upright, (1.0, 1.0, 0.0)), 0.07)
