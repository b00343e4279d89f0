"""The scripted browser operator's projection (workcell.view.operator.project), without a browser:
a point of base_link to page pixels through a camera in viser's convention (OpenCV axes, vertical
field of view, device pixels into a CSS canvas box)."""
import math

import numpy as np
import pytest

from workcell.geometry import matrix_quaternion
from workcell.view.operator import project

IMAGE = (800, 600)                      # device pixels
BOX = (10.0, 20.0, 400.0, 300.0)        # the canvas on the page, CSS pixels (device pixel ratio 2)
FOV = math.radians(60.0)


def test_the_optical_axis_lands_on_the_canvas_centre_and_x_right_y_down():
    identity = (1.0, 0.0, 0.0, 0.0)     # camera axes = base axes: looking along +z, y down
    cx, cy = BOX[0] + BOX[2] / 2, BOX[1] + BOX[3] / 2
    assert project((0, 0, 2.0), (0, 0, 0), identity, FOV, IMAGE, BOX) == pytest.approx((cx, cy))
    f = IMAGE[1] / 2 / math.tan(FOV / 2)     # device pixels
    x, y = project((0.1, 0.0, 1.0), (0, 0, 0), identity, FOV, IMAGE, BOX)
    assert x - cx == pytest.approx(f * 0.1 * 0.5) and y == pytest.approx(cy)
    x, y = project((0.0, 0.2, 1.0), (0, 0, 0), identity, FOV, IMAGE, BOX)
    assert y - cy == pytest.approx(f * 0.2 * 0.5) and x == pytest.approx(cx)
    # The top edge of the field of view is the canvas's top edge.
    _, y = project((0.0, -math.tan(FOV / 2), 1.0), (0, 0, 0), identity, FOV, IMAGE, BOX)
    assert y == pytest.approx(BOX[1])


def test_a_camera_looking_at_the_robot_from_the_front_sees_up_as_up_and_base_y_to_the_right():
    # At +x looking back along -x, base z up: camera x (right) = base +y, y (down) = base -z,
    # z (forward) = base -x (the columns of the camera's rotation in base_link).
    R = np.column_stack([[0, 1, 0], [0, 0, -1], [-1, 0, 0]]).astype(float)
    wxyz = matrix_quaternion(R)
    position = (2.0, 0.0, 0.5)
    cx, cy = BOX[0] + BOX[2] / 2, BOX[1] + BOX[3] / 2
    assert project((0.0, 0.0, 0.5), position, wxyz, FOV, IMAGE, BOX) == pytest.approx((cx, cy))
    x_up, y_up = project((0.0, 0.0, 0.8), position, wxyz, FOV, IMAGE, BOX)
    assert y_up < cy and x_up == pytest.approx(cx)
    x_right, _ = project((0.0, 0.3, 0.5), position, wxyz, FOV, IMAGE, BOX)
    assert x_right > cx
    # Nearer points move further on the screen for the same offset (perspective).
    x_near, _ = project((1.0, 0.3, 0.5), position, wxyz, FOV, IMAGE, BOX)
    assert x_near > x_right


def test_a_point_behind_or_at_the_camera_has_no_screen_position():
    identity = (1.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="behind the camera"):
        project((0.0, 0.0, -1.0), (0, 0, 0), identity, FOV, IMAGE, BOX)
    with pytest.raises(ValueError, match="behind the camera"):
        project((0.3, 0.0, 0.01), (0, 0, 0), identity, FOV, IMAGE, BOX)
    with pytest.raises(ValueError):
        project((0.0, 0.0, float("nan")), (0, 0, 0), identity, FOV, IMAGE, BOX)
