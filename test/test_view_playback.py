"""Log playback in a real headless browser (Debian's Chromium through workcell.view.browser): the page
loads and fetches nothing off 127.0.0.1; the slider set in the browser shows the logged joints at
that time (the scene's robot and the slider's own number); the robot's render differs from the
empty scene's where the robot is; frames rendered at two times where the arm moved differ where
the arm is and hardly elsewhere; a log cut short plays up to the cut and
the page says at which byte. The logs are written here (bench/bench_view.py's synthetic cell log,
6 s), no cell runs.
"""
import io
import os
import sys
import time

import numpy as np
import pytest

from workcell import _core, logfile, paths
from workcell.view import browser, playback

sys.path.insert(0, str(paths.ROOT / "bench"))
import bench_view  # noqa: E402

pytestmark = pytest.mark.skipif(not os.path.exists(browser.CHROMIUM), reason="install Debian's chromium: tools/workcell setup")

SIZE = (1280, 800)
PANEL_LEFT = 940   # the side panel's left edge at this size: its text changes with the time


@pytest.fixture(scope="module")
def log_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("view_playback") / "cell.lcm"
    bench_view.write_cell_log(path, seconds=6.0, cloud_points=300, event_period_s=2.0)
    return path


@pytest.fixture(scope="module")
def robot():
    return _core.Robot()


@pytest.fixture(scope="module")
def chromium():
    with browser.launch() as b:
        yield b


@pytest.fixture
def served(log_path):
    pb, server = playback.open_playback(log_path)
    yield pb, server
    pb.close()
    server.stop()


def url_of(server):
    return "http://127.0.0.1:%d/" % server.get_port()


def wait_until(condition, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def test_the_page_loads_and_requests_nothing_off_this_host(served, chromium):
    pb, server = served
    with browser.open_page(url_of(server), SIZE, browser=chromium) as page:
        browser.wait_for_scene(page, pb.time_text(0.0))
        assert len(page.workcell_requests) >= 2          # the page and its websocket were seen
        assert any(url.startswith("ws://127.0.0.1") for url in page.workcell_requests)
        assert browser.requests_off_host(page) == []
        assert page.locator("canvas").count() >= 1


def test_requests_off_host_sees_a_foreign_url(served, chromium):
    """The check above could fail: a request to another host is listed."""
    pb, server = served
    with browser.open_page(url_of(server), SIZE, browser=chromium) as page:
        browser.wait_for_scene(page)
        page.route("http://192.0.2.1/**", lambda route: route.abort())   # seen, never sent
        page.evaluate("() => { const i = new Image(); i.src = 'http://192.0.2.1/x.png'; }")
        for _ in range(100):          # Playwright delivers the page's events while it is called
            if browser.requests_off_host(page):
                break
            page.wait_for_timeout(100)
        assert browser.requests_off_host(page) == ["http://192.0.2.1/x.png"]


def test_the_slider_in_the_browser_shows_the_logged_joints_at_t(served, chromium, log_path):
    pb, server = served
    statuses = logfile.read_channel(log_path, "CONTROLLER_STATUS")
    with browser.open_page(url_of(server), SIZE, browser=chromium) as page:
        browser.wait_for_scene(page, pb.time_text(0.0))
        slider = page.locator('[id="%s"]' % pb._slider._impl.uuid)
        number = slider.locator("xpath=..").locator("input").last
        for t in (3.25, 1.5):
            number.fill("%g" % t)                     # typed as a user would
            number.press("Enter")
            assert wait_until(lambda: pb.time == t), "the server never sought to %g (at %g)" % (t, pb.time)
            i = int(np.searchsorted(statuses.times, t, side="right")) - 1
            np.testing.assert_array_equal(pb.scene.robot_joints_shown(), statuses.messages[i].joint_position)
            browser.wait_for_scene(page, pb.time_text(t))   # the page got the draw of t
            assert slider.locator('[role="slider"]').get_attribute("aria-valuenow") == "%g" % t
            assert number.input_value() == "%g" % t


def arm_box(robot, times, camera):
    """The image box (x0, y0, x1, y1) of the arm's link origins at `times` on the synthetic log's
    sines, seen from `camera` with viser's default 75-degree vertical field of view, padded."""
    position, look_at = (np.array(v, float) for v in camera)
    forward = (look_at - position) / np.linalg.norm(look_at - position)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    focal = (SIZE[1] / 2) / np.tan(np.radians(75.0) / 2)
    points = []
    for t in times:
        q = bench_view.HOME + 0.4 * np.sin(2 * np.pi * t / 20.0 + np.arange(6))
        points += [T[:3, 3] for T in robot.link_poses(q)] + [robot.frame_pose(q, "tcp")[:3, 3]]
    pixels = []
    for p in points:
        d = p - position
        pixels.append((SIZE[0] / 2 + focal * (d @ right) / (d @ forward), SIZE[1] / 2 - focal * (d @ up) / (d @ forward)))
    pixels = np.array(pixels)
    pad = 70
    return (int(pixels[:, 0].min()) - pad, int(pixels[:, 1].min()) - pad,
            int(pixels[:, 0].max()) + pad, int(pixels[:, 1].max()) + pad)


def test_frames_at_two_times_differ_where_the_arm_is(log_path, chromium, tmp_path, robot):
    from PIL import Image
    times = (0.2, 5.0)            # joint 1 turns 0.4 rad between them, the others too
    frames = []
    for t in times:
        png = playback.render_log_frame(log_path, tmp_path / ("at_%g.png" % t), t, size=SIZE, browser=chromium)
        frames.append(np.asarray(Image.open(png).convert("RGB")).astype(int))
        assert frames[-1].shape == (SIZE[1], SIZE[0], 3)
    changed = np.abs(frames[0] - frames[1]).sum(axis=2) > 30
    x0, y0, x1, y1 = arm_box(robot, times, playback.DEFAULT_CAMERA)
    inside = np.zeros_like(changed)
    inside[max(y0, 0):y1, max(x0, 0):min(x1, PANEL_LEFT)] = True
    scene = np.zeros_like(changed)
    scene[:, :PANEL_LEFT] = True
    moved_inside = changed[inside].mean()
    moved_outside = changed[scene & ~inside].mean()
    assert moved_inside > 0.02, "the arm's region hardly changed: %.4f" % moved_inside
    assert moved_outside < moved_inside / 10, "outside the arm: %.4f, inside %.4f" % (moved_outside, moved_inside)


def test_the_robot_shows_where_an_empty_scene_is_empty(served, chromium, robot):
    from PIL import Image
    pb, server = served
    pb.seek(2.0)
    camera = playback.DEFAULT_CAMERA
    frames = []
    with browser.open_page(browser.camera_url(url_of(server), camera), SIZE, browser=chromium) as page:
        for shown in (True, False):
            pb.scene.show_robot(shown)
            marker = server.gui.add_markdown("robot %s" % ("shown" if shown else "hidden"))
            browser.wait_for_scene(page, "robot %s" % ("shown" if shown else "hidden"))
            frames.append(np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(int))
            marker.remove()
    differs = np.abs(frames[0] - frames[1]).sum(axis=2) > 30
    x0, y0, x1, y1 = arm_box(robot, (2.0,), camera)
    inside = np.zeros_like(differs)
    inside[max(y0, 0):y1, max(x0, 0):min(x1, PANEL_LEFT)] = True
    scene = np.zeros_like(differs)
    scene[:, :PANEL_LEFT] = True
    at_robot, elsewhere = differs[inside].mean(), differs[scene & ~inside].mean()
    assert at_robot > 0.05, "the robot's region looks like the empty scene's: %.4f" % at_robot
    # Elsewhere only its shadow on the table may differ.
    assert elsewhere < at_robot / 10, "away from the robot: %.4f, at it %.4f" % (elsewhere, at_robot)


def test_a_cut_log_plays_up_to_the_cut_and_the_page_says_where(log_path, tmp_path, chromium):
    index = logfile.LogIndex(log_path)
    statuses = index.channel("CONTROLLER_STATUS")
    i = int(np.searchsorted(statuses.times, 4.0))
    at = int(statuses.offsets[i]) + 50
    last_complete = int(statuses.offsets[i])
    index.close()
    cut = tmp_path / "cut.lcm"
    cut.write_bytes(log_path.read_bytes()[:at])
    with pytest.warns(logfile.LogTruncatedWarning):
        pb, server = playback.open_playback(cut)
    try:
        assert pb.damage[0] == last_complete and pb.duration < 4.0005
        pb.seek(5.0)                                   # past the cut: the last complete moment
        assert pb.time == pb.duration
        with browser.open_page(url_of(server), SIZE, browser=chromium) as page:
            browser.wait_for_scene(page, "the log is damaged at byte %d" % last_complete)
            text = page.inner_text("body")
            assert "it plays up to %.3f s" % pb.duration in text
            assert pb.time_text(pb.duration) in text
    finally:
        pb.close()
        server.stop()
