"""The scripted browser operator: the one place for what a person does with the mouse on the live
view's page — find a point of the scene on the screen through the camera the browser reports,
drag one of the drive gizmo's arrows, click a GUI checkbox or button by its label — for the demo
(workcell.demo.view) and the browser tests (test/test_view_drive.py).

    op = Operator(page, server, panel, wait=until)   # a Playwright Page on the view, its viser
    op.wait_for_camera()                             # server and DrivePanel
    op.click_checkbox("Deadman")
    goal = op.drag_gizmo(axis=1, distance=0.05)     # 4x4: where the drag puts the gizmo

The mouse goes where a person's would: the screen position of the arrow is computed from the
camera the browser itself reported to the server (viser's per-client camera: OpenCV axes, x
right, y down, z forward, a vertical field of view), so a drag that misses the arrow (a wrong
projection, a camera that moved) orbits the camera instead, and `drag_gizmo` says so.
"""
from __future__ import annotations

import time

import numpy as np

from workcell.geometry import quaternion_matrix

# Where along an arrow the mouse takes it (a fraction of the gizmo's scale): between the rotation
# rings (about 0.8 of the scale) and the centre, where the arrows meet.
GRAB = 0.5
# Mouse move events per drag: enough that the browser reports intermediate poses of the gizmo.
DRAG_STEPS = 12


class NoScene:
    """A live view's scene that draws nothing. Software WebGL renders the robot at seconds a frame
    on a loaded 2-core host, and every Playwright action waits for frames; where the gizmo and
    the panel are what is to be seen, a caller may draw this instead (and say so)."""

    def draw(self, state):
        pass


def project(point, camera_position, camera_wxyz, fov, image_size, canvas_box):
    """Page pixels (CSS, x right, y down) of `point` (base_link, the scene's root) seen by a camera
    at `camera_position` with orientation `camera_wxyz` (OpenCV axes: x right, y down, z forward),
    vertical field of view `fov` (rad), rendering `image_size` (width, height) device pixels into
    the canvas at `canvas_box` (x, y, width, height: CSS pixels on the page). ValueError for a
    point behind the camera or within 5 cm of its plane (no meaningful screen position)."""
    R = quaternion_matrix(*camera_wxyz)
    x, y, z = R.T @ (np.asarray(point, float) - np.asarray(camera_position, float))
    if not z > 0.05:
        raise ValueError("the point is behind the camera (depth %.3f m)" % z)
    width, height = float(image_size[0]), float(image_size[1])
    f = height / 2.0 / np.tan(fov / 2.0)
    bx, by, bw, _ = canvas_box
    scale = bw / width           # device pixels -> CSS pixels
    return (bx + (width / 2.0 + f * x / z) * scale, by + (height / 2.0 + f * y / z) * scale)


def poll(done, what, timeout_s=60.0):
    """Wait for done() by the wall clock (the default wait of an Operator); TimeoutError naming
    `what` after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what}: not within {timeout_s:g} s")
        time.sleep(0.01)


class Operator:
    """A person at `page` (a Playwright Page showing the live view served by `server`, a viser
    server, with the DrivePanel `panel`). `wait(done, what)` returns when done() is true and
    raises naming `what` otherwise (a test bounds it in the controller's time); default: poll."""

    def __init__(self, page, server, panel, *, wait=None):
        self.page, self.server, self.panel = page, server, panel
        self.wait = wait or poll

    # -- seeing ------------------------------------------------------------------------------------

    def frame(self):
        """Return when the browser has drawn what the server sent (two animation frames)."""
        self.page.evaluate("() => new Promise(done => requestAnimationFrame(() => requestAnimationFrame(done)))")

    def camera(self):
        """The camera handle of the (first) browser connected to the server (viser's; its
        properties assert until the browser's first camera message: wait_for_camera first);
        RuntimeError when no browser is connected."""
        clients = list(self.server.get_clients().values())
        if not clients:
            raise RuntimeError("no browser connected to the view")
        return clients[0].camera

    def camera_known(self) -> bool:
        try:
            return self.camera().image_width > 0
        except (RuntimeError, AssertionError):   # no browser, or no camera message from it yet
            return False

    def wait_for_camera(self):
        self.wait(self.camera_known, "the browser's camera")

    def to_screen(self, point):
        """Page pixels (CSS) of a point in base_link, through the camera the browser reported."""
        cam = self.camera()
        box = self.page.locator("canvas").first.bounding_box()
        return project(point, cam.position, cam.wxyz, cam.fov, (cam.image_width, cam.image_height),
                       (box["x"], box["y"], box["width"], box["height"]))

    # -- acting ------------------------------------------------------------------------------------

    def click_checkbox(self, label):
        """Click the GUI checkbox labelled `label` (toggles it, as a person's click does)."""
        self.page.get_by_label(label, exact=True).click()

    def click_button(self, label):
        self.page.get_by_role("button", name=label, exact=True).click()

    def drag_gizmo(self, axis, distance, *, grab=GRAB, steps=DRAG_STEPS):
        """Drag the gizmo's arrow `axis` (0, 1, 2: its own x, y, z) by `distance` m with the mouse;
        returns where that puts the gizmo (4x4) if the drag is followed exactly. Raises
        AssertionError when the drag moved the camera (the mouse missed the arrow)."""
        from workcell.view.drive import GIZMO_SCALE, gizmo_pose
        self.frame()
        T = gizmo_pose(self.panel.gizmo.wxyz, self.panel.gizmo.position)
        a, p = T[:3, axis], T[:3, 3]
        start = self.to_screen(p + grab * GIZMO_SCALE * a)
        end = self.to_screen(p + (grab * GIZMO_SCALE + distance) * a)
        camera = np.array(self.camera().position)
        reported = self.panel.gizmo.update_timestamp
        self.page.mouse.move(*start)
        self.page.mouse.down()
        self.page.mouse.move(*end, steps=steps)
        self.page.mouse.up()
        # The browser reported a drag of the gizmo (the mouse took the arrow, not the camera: the
        # camera did not orbit).
        self.wait(lambda: self.panel.gizmo.update_timestamp > reported, "the browser's report of the gizmo drag")
        self.frame()
        if np.linalg.norm(np.array(self.camera().position) - camera) >= 1e-6:
            raise AssertionError("the drag moved the camera: the mouse missed the gizmo's arrow")
        goal = T.copy()
        goal[:3, 3] += distance * a
        return goal

    def gizmo_position(self):
        return np.asarray(self.panel.gizmo.position, float)
